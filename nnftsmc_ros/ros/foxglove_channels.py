"""
What the Foxglove bridge keeps track of, without rclpy or the Foxglove SDK.

- :func:`parse_settings` validates the bridge's parameters (:data:`PARAMETERS`) into
  :class:`Settings`; :func:`check_endpoint` the ``host`` / ``port`` pair.
- :class:`ChannelBook` decides which graph topics become Foxglove channels (all visible
  topics by default, or the ``topics`` parameter), looks up their ros2msg schema (the text a
  rosbag2 MCAP schema holds, :func:`nnftsmc_ros.bags.schema.resolve_schema`), keeps the topic
  <-> channel id map, counts the Foxglove clients subscribed to each channel (the bridge
  subscribes to a ROS topic only while someone watches it) and the messages forwarded, and
  records each topic that cannot be bridged (skipped once, with the reason, and counted).
- :func:`build_layout` returns the shipped Foxglove layout
  (``config/foxglove/nnftsmc_layout.json``): a 3D panel of the arm (its URDF from
  :data:`ROBOT_DESCRIPTION_TOPIC`, posed by :data:`TF_TOPIC`) with the reference ghost
  (:data:`GHOST_DESCRIPTION_TOPIC`, frames ``ref/...``) beside plots of q vs q_d per joint, the
  tracking errors e1 = q - q_d, the torques tau, the DDPG compensation a and the compensator
  version, all on one time base (receive time).
"""

import ipaddress
from typing import Callable, Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple

from ..bags.errors import SchemaError
from ..bags.schema import normalize_type_name, resolve_schema
from ..names import (COMMANDS_TOPIC, CONTROLLER_STATE_TOPIC, JOINT_NAMES, JOINT_STATES_TOPIC,
                     REFERENCE_TOPIC)

#: Defaults of the bridge's ``host`` and ``port`` parameters (loopback: nothing leaves the
#: machine unless asked).
DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
#: How the channels are advertised: ROS 2 .msg schemas, CDR-serialized messages.
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
#: The capabilities the bridge advertises (``foxglove.websocket.Capability`` names of
#: foxglove-sdk 0.30): the connection graph (the Topic Graph panel: which node publishes and
#: subscribes to what, and provides which service).  Not advertised, because the bridge does
#: not do them: ``ClientPublish`` (clients publishing into the graph), ``Parameters``,
#: ``Services``, ``Time`` (the messages carry their receive time, not sim time) and
#: ``PlaybackControl`` (a live graph, no playback).
CAPABILITIES = ('ConnectionGraph',)

#: The 3D view's channels (bridge parameter ``robot``; ``nnftsmc_ros.arm.kinematics``): the
#: URDF (std_msgs/String, sent to every client that subscribes, as a latched topic is), the
#: transforms of every URDF joint (foxglove.FrameTransforms, real arm and ghost), and the
#: ghost's URDF (links ``ref/<link>``, translucent).  ROS topics of these names are not
#: bridged while the 3D view is on (the bridge's own channels have them).
ROBOT_DESCRIPTION_TOPIC = '/robot_description'
TF_TOPIC = '/tf'
GHOST_DESCRIPTION_TOPIC = '/reference/robot_description'
VIEW_TOPICS = (ROBOT_DESCRIPTION_TOPIC, TF_TOPIC, GHOST_DESCRIPTION_TOPIC)
#: Default rate of the transforms, Hz (the latest /joint_states and /reference at each tick:
#: 1 in 20 of arm_sim's 1 kHz states).
DEFAULT_TF_RATE = 50.0
#: Highest ``tf_rate`` accepted, Hz.
MAX_TF_RATE = 1000.0


#: The bridge's parameters: name -> (default, description).
PARAMETERS = {
    'topics': ([], 'topics to serve; empty: every visible topic, also later ones'),
    'host': (DEFAULT_HOST, 'address the WebSocket server listens on (127.0.0.1: this '
             'machine only)'),
    'port': (DEFAULT_PORT, 'TCP port of the WebSocket server; 0: any free port'),
    'include_hidden': (False, 'with topics empty, also serve hidden topics'),
    'qos_depth': (10, 'depth of the ROS subscriptions, messages (KEEP_LAST)'),
    'discovery_period': (0.5, 'graph polling period, s'),
    'report_period': (0.0, 'counter logging period, s; 0: only at the end'),
    'executor': ('single', 'executor: single (the EventsExecutor is not supported here)'),
    'robot': ('', 'the arm of the 3D view: paper_arm, ur5, panda, kinova or a URDF path; '
              'empty: no 3D view'),
    'tf_rate': (DEFAULT_TF_RATE, 'rate of the 3D view transforms, Hz'),
    'reference_ghost': (True, 'also show the reference q_d as a translucent arm (ref/...)'),
}


class Settings(NamedTuple):
    """The bridge's validated parameters (see :data:`PARAMETERS`)."""

    topics: Tuple[str, ...]
    host: str
    port: int
    include_hidden: bool
    qos_depth: int
    discovery_period: float
    report_period: float
    robot: str = ''
    tf_rate: float = DEFAULT_TF_RATE
    reference_ghost: bool = True


def _number(name, value, kind, minimum, exclusive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'parameter {name} must be a number, got {value!r}')
    if kind is int and value != int(value):
        raise ValueError(f'parameter {name} must be a whole number, got {value!r}')
    value = kind(value)
    if not (value > minimum if exclusive else value >= minimum) or value != value \
            or value in (float('inf'), float('-inf')):
        raise ValueError(f'parameter {name} must be {">" if exclusive else ">="} {minimum} '
                         f'and finite, got {value!r}')
    return value


def parse_settings(values: dict) -> Settings:
    """Return the :class:`Settings` of parameter values; raise ValueError naming a bad one."""
    topics = values.get('topics') or []
    if isinstance(topics, str):
        topics = [topics]
    if not all(isinstance(t, str) for t in topics):
        raise ValueError(f'parameter topics must be a list of topic names, got {topics!r}')
    include_hidden = values.get('include_hidden', False)
    if not isinstance(include_hidden, bool):
        raise ValueError(f'parameter include_hidden must be true or false, got '
                         f'{include_hidden!r}')
    host, port = check_endpoint(values.get('host', DEFAULT_HOST),
                                values.get('port', DEFAULT_PORT))
    if values.get('executor', 'single') != 'single':
        # With rclpy's EventsExecutor the bridge stopped serving within seconds in both
        # tries (connections refused, a subscription without data; cause not found).
        raise ValueError(f'parameter executor must be single for the bridge, got '
                         f'{values.get("executor")!r}')
    robot = values.get('robot', '') or ''
    if not isinstance(robot, str):
        raise ValueError(f'parameter robot must be a robot name or a URDF path, got {robot!r}')
    ghost = values.get('reference_ghost', True)
    if not isinstance(ghost, bool):
        raise ValueError(f'parameter reference_ghost must be true or false, got {ghost!r}')
    tf_rate = _number('tf_rate', values.get('tf_rate', DEFAULT_TF_RATE), float, 0.0,
                      exclusive=True)
    if tf_rate > MAX_TF_RATE:
        raise ValueError(f'parameter tf_rate must be <= {MAX_TF_RATE:g} Hz, got {tf_rate!r}')
    return Settings(
        robot=robot.strip(), tf_rate=tf_rate, reference_ghost=ghost,
        topics=tuple(absolute_topic(t) for t in topics if t.strip()), host=host, port=port,
        include_hidden=include_hidden,
        qos_depth=_number('qos_depth', values.get('qos_depth', 10), int, 1),
        discovery_period=_number('discovery_period', values.get('discovery_period', 0.5),
                                 float, 0.0, exclusive=True),
        report_period=_number('report_period', values.get('report_period', 0.0), float, 0.0))


def absolute_topic(name: str) -> str:
    """Return ``name`` with a leading slash (topic names from parameters)."""
    name = str(name).strip()
    return name if name.startswith('/') else '/' + name


def is_hidden(name: str) -> bool:
    """Return True for a hidden topic (a name part starting with an underscore)."""
    return any(part.startswith('_') for part in name.split('/') if part)


def check_endpoint(host, port) -> Tuple[str, int]:
    """
    Return (host, port) of the WebSocket server, or raise ValueError with the reason.

    ``port`` is 0 (any free port) to 65535; ``host`` is an IP address or a host name.
    """
    if isinstance(port, bool) or not isinstance(port, int):
        raise ValueError(f'port must be an integer, got {port!r}')
    if not 0 <= port <= 65535:
        raise ValueError(f'port must be 0 (any free port) to 65535, got {port}')
    host = str(host).strip()
    if not host:
        raise ValueError('host must not be empty (127.0.0.1 serves this machine only)')
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if not all(part and len(part) < 64 and part.replace('-', '').isalnum()
                   for part in host.split('.')):
            raise ValueError(f'host {host!r} is neither an IP address nor a host name') from None
    return host, port


class GraphView(NamedTuple):
    """The connection graph: topic -> publisher / subscriber node names, service -> nodes."""

    published: Dict[str, Tuple[str, ...]]
    subscribed: Dict[str, Tuple[str, ...]]
    services: Dict[str, Tuple[str, ...]]


def graph_view(topics, publishers, subscribers, services) -> GraphView:
    """
    Return the :class:`GraphView` of what the graph API gave, sorted and de-duplicated.

    ``topics``: names; ``publishers(topic)`` / ``subscribers(topic)``: node names;
    ``services``: (service, node name) pairs.  Topics nobody publishes (subscribes to) are
    left out of ``published`` (``subscribed``).
    """
    published, subscribed, provided = {}, {}, {}
    for topic in topics:
        for table, names in ((published, publishers(topic)), (subscribed, subscribers(topic))):
            names = tuple(sorted(set(names)))
            if names:
                table[topic] = names
    for service, node in services:
        provided.setdefault(service, set()).add(node)
    return GraphView(dict(sorted(published.items())), dict(sorted(subscribed.items())),
                     {k: tuple(sorted(v)) for k, v in sorted(provided.items())})


class TopicPlan(NamedTuple):
    """A topic to advertise: its name, its type ``pkg/msg/Type`` and its ros2msg schema."""

    topic: str
    type_name: str
    schema: str


class ChannelBook:
    """
    Topic selection, schemas, channel ids, subscriber counts and counters of the bridge.

    Single-threaded: the node calls it from its executor only.  ``resolve`` (default
    :func:`resolve_schema`) maps a type name to its ros2msg text or raises SchemaError.
    """

    def __init__(self, topics: Iterable[str] = (), include_hidden: bool = False,
                 resolve: Callable[[str], str] = resolve_schema, reserved: Iterable[str] = ()):
        """Bridge ``topics`` (empty: every visible topic) but never ``reserved`` ones."""
        self.wanted = [absolute_topic(t) for t in topics]
        self.reserved = frozenset(absolute_topic(t) for t in reserved)
        self.include_hidden = bool(include_hidden)
        self.resolve = resolve
        self.types: Dict[str, str] = {}          # topic -> type of its channel
        self.channel_of: Dict[str, int] = {}     # topic -> channel id
        self.topic_of: Dict[int, str] = {}       # channel id -> topic
        self.watchers: Dict[int, int] = {}       # channel id -> subscribed clients
        self.forwarded: Dict[str, int] = {}      # topic -> messages logged to the channel
        self.failed: Dict[str, Tuple[Tuple[str, ...], str]] = {}  # topic -> (types, reason)
        self.skipped = 0                          # topics refused (each distinct refusal)
        self.log_errors = 0                       # messages that could not be logged

    # -- discovery -------------------------------------------------------------------------

    def selected(self, topic: str) -> bool:
        """Return whether ``topic`` is to be bridged."""
        if topic in self.reserved:
            return False
        if self.wanted:
            return topic in self.wanted
        return self.include_hidden or not is_hidden(topic)

    def plan(self, topic: str, types: Sequence[str]) -> Optional[TopicPlan]:
        """
        Return the plan of a newly seen topic, or None (not selected, known, or refused).

        A topic whose type has no schema is recorded in :attr:`failed` and counted once
        (again only if its types change).  A topic of several types takes the first.
        """
        types = tuple(str(t) for t in types)
        if topic in self.channel_of or not types or not self.selected(topic):
            return None
        if topic in self.failed and self.failed[topic][0] == types:
            return None
        try:
            type_name = normalize_type_name(types[0])
            schema = self.resolve(type_name)
        except SchemaError as err:
            self.fail(topic, types, str(err))
            return None
        return TopicPlan(topic, type_name, schema)

    def fail(self, topic: str, types: Sequence[str], reason: str) -> None:
        """Record that ``topic`` (of ``types``) cannot be bridged, and count it."""
        self.failed[topic] = (tuple(types), reason)
        self.skipped += 1

    def add(self, plan: TopicPlan, channel_id: int) -> None:
        """Record the channel advertised for ``plan``."""
        self.types[plan.topic] = plan.type_name
        self.channel_of[plan.topic] = int(channel_id)
        self.topic_of[int(channel_id)] = plan.topic
        self.watchers[int(channel_id)] = 0
        self.forwarded[plan.topic] = 0
        self.failed.pop(plan.topic, None)

    def missing(self) -> List[str]:
        """Return the requested topics that have no channel yet."""
        return [t for t in self.wanted if t not in self.channel_of]

    # -- Foxglove clients ------------------------------------------------------------------

    def client_subscribed(self, channel_id: int) -> Optional[str]:
        """Count a client subscription; return the topic if it is the channel's first."""
        channel_id = int(channel_id)
        if channel_id not in self.topic_of:
            return None
        self.watchers[channel_id] += 1
        return self.topic_of[channel_id] if self.watchers[channel_id] == 1 else None

    def client_unsubscribed(self, channel_id: int) -> Optional[str]:
        """Count a client leaving a channel; return the topic if nobody watches it now."""
        channel_id = int(channel_id)
        if not self.watchers.get(channel_id):
            return None
        self.watchers[channel_id] -= 1
        return self.topic_of[channel_id] if self.watchers[channel_id] == 0 else None

    # -- messages --------------------------------------------------------------------------

    def count(self, topic: str) -> None:
        """Count one message forwarded on ``topic``."""
        self.forwarded[topic] = self.forwarded.get(topic, 0) + 1

    def stats(self) -> dict:
        """Return the counters: channels, forwarded messages, refused topics, log errors."""
        return {'channels': dict(self.types), 'forwarded': dict(self.forwarded),
                'total': sum(self.forwarded.values()), 'skipped': self.skipped,
                'failed_topics': {k: v[1] for k, v in self.failed.items()},
                'watched': sorted(self.topic_of[c] for c, n in self.watchers.items() if n),
                'log_errors': self.log_errors}

    def summary(self) -> str:
        """Return the counters as one log line."""
        s = self.stats()
        per_topic = ', '.join(f'{k}: {v}' for k, v in sorted(s['forwarded'].items()) if v)
        return (f'{s["total"]} messages forwarded ({per_topic or "none"}); '
                f'{len(s["channels"])} channels; {s["skipped"]} topics skipped '
                f'({", ".join(sorted(s["failed_topics"])) or "none"}); '
                f'{s["log_errors"]} log errors')


# --------------------------------------------------------------------------------------------
# The shipped layout (the Foxglove app's "Import from file..." format)
# --------------------------------------------------------------------------------------------

#: Keys of every Plot panel config of the layout (the app's PlotConfig).
_PLOT_DEFAULTS = {
    'showXAxisLabels': True, 'showYAxisLabels': True, 'showLegend': True,
    'legendDisplay': 'top', 'showPlotValuesInLegend': True, 'isSynced': True,
    'xAxisVal': 'timestamp', 'sidebarDimension': 240,
}


def _series(path: str, label: str, color: str) -> dict:
    return {'value': path, 'enabled': True, 'timestampMethod': 'receiveTime',
            'label': label, 'color': color}


def _plot(title: str, y_label: str, series: List[dict]) -> dict:
    return {'title': title, 'paths': series, 'yAxisLabel': y_label, **_PLOT_DEFAULTS}


#: Colours of the joints' series (matplotlib's tab10; joint j: JOINT_COLORS[j % 10]); for one
#: joint's q vs q_d, the first two (measured, reference).
JOINT_COLORS = ('#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2',
                '#7f7f7f', '#bcbd22', '#17becf')


def state_index(name: str, n: int) -> int:
    """Return the index of entry ``name`` in an n-joint arm's ``/controller/state``."""
    from ..control.step import state_layout
    return state_layout(n).index(name)


def layout_panels(joint_names: Sequence[str] = JOINT_NAMES) -> Dict[str, dict]:
    """
    Return the Plot panels of the layout by panel id (``Plot!<name>``), for the arm's joints.

    One q vs q_d plot per joint (titled with the model's joint name, URDF order = the index in
    ``/joint_states`` and ``/reference``), then e1, tau and a of every joint in one plot each
    (``/controller/state`` entries of :func:`nnftsmc_ros.control.step.state_layout`), and the
    compensator version.
    """
    n = len(joint_names)
    colors = [JOINT_COLORS[j % len(JOINT_COLORS)] for j in range(max(n, 2))]
    panels = {}
    for j, joint in enumerate(joint_names):
        panels[f'Plot!q_{joint}'] = _plot(
            f'{joint}: q vs q_d (rad)', 'rad',
            [_series(f'{JOINT_STATES_TOPIC}.position[{j}]', f'q{j + 1}', colors[0]),
             _series(f'{REFERENCE_TOPIC}.position[{j}]', f'q_d{j + 1}', colors[1])])
    panels['Plot!errors'] = _plot(
        'tracking errors e1 = q - q_d (rad)', 'rad',
        [_series(f'{CONTROLLER_STATE_TOPIC}.data[{state_index(f"e1_{j + 1}", n)}]',
                 f'e1_{j + 1}', colors[j]) for j in range(n)])
    panels['Plot!torques'] = _plot(
        'torques tau (N m)', 'N m',
        [_series(f'{COMMANDS_TOPIC}.data[{j}]', f'tau{j + 1}', colors[j]) for j in range(n)])
    panels['Plot!compensation'] = _plot(
        'DDPG compensation a (N m)', 'N m',
        [_series(f'{CONTROLLER_STATE_TOPIC}.data[{state_index(f"a{j + 1}", n)}]',
                 f'a{j + 1}', colors[j]) for j in range(n)])
    panels['Plot!version'] = _plot(
        'compensator version (-1: none)', 'version',
        [_series(f'{CONTROLLER_STATE_TOPIC}.data[{state_index("compensator_version", n)}]',
                 'version', colors[0])])
    return panels


#: Id of the layout's 3D panel and of its ghost layer.
PANEL_3D = '3D!arm'
GHOST_LAYER = 'reference_ghost'
#: Opacity of the ghost layer (the ghost URDF's own colour is translucent too).
GHOST_OPACITY = 0.35


def three_d_panel() -> dict:
    """
    Return the 3D panel's config: the arm from /robot_description, the ghost as a layer.

    Both robots are posed by the bridge's transforms (``controlMode`` ``transforms``; frame
    names = URDF link names, the ghost's prefixed ``ref/`` in its own URDF, so the layer's
    ``framePrefix`` stays empty).  Keys are those of the SDK's layout model
    (``foxglove.layouts.ThreeDeeConfig``, ``BaseRendererUrdfTopicSettings``,
    ``BaseRendererUrdfLayerSettings``).
    """
    return {
        'title': 'arm (3D): q solid, reference q_d translucent',
        'topics': {ROBOT_DESCRIPTION_TOPIC: {'visible': True, 'controlMode': 'transforms',
                                             'displayMode': 'auto'}},
        'layers': {GHOST_LAYER: {
            'visible': True, 'instanceId': GHOST_LAYER, 'layerId': 'foxglove.Urdf',
            'label': 'reference q_d (ghost)', 'order': 1, 'sourceType': 'topic',
            'topic': GHOST_DESCRIPTION_TOPIC, 'framePrefix': '', 'controlMode': 'transforms',
            'displayMode': 'visual', 'opacity': GHOST_OPACITY}},
    }


def _split(items: List, direction: str):
    """Return a mosaic tree of ``items`` side by side along ``direction``, equal shares."""
    if len(items) == 1:
        return items[0]
    share = round(100.0 / len(items), 1)
    return {'first': items[0], 'second': _split(items[1:], direction), 'direction': direction,
            'splitPercentage': int(share) if share.is_integer() else share}


def build_layout(joint_names: Sequence[str] = JOINT_NAMES) -> dict:
    """
    Return the Foxglove layout: the 3D panel on the left, rows of two plots beside it.

    Plots (:func:`layout_panels`), two per row in order: q vs q_d of every joint, then the
    errors e1, the torques tau, the compensation a and the compensator version; the paper
    arm's two joints give three rows (q of joint 1 and joint 2; e1 and tau; a and the
    version), an arm of 7 joints six.  The structure is the app's exported layout
    (``configById``, a mosaic ``layout`` tree of ``first`` / ``second`` / ``direction`` /
    ``splitPercentage``, ``globalVariables``, ``userNodes``, ``playbackConfig``).
    """
    panels = layout_panels(joint_names)
    ids = list(panels)
    rows = [_split(ids[i:i + 2], 'row') for i in range(0, len(ids), 2)]
    mosaic = {'first': PANEL_3D, 'second': _split(rows, 'column'), 'direction': 'row',
              'splitPercentage': 40}
    return {'configById': {PANEL_3D: three_d_panel(), **panels},
            'globalVariables': {}, 'userNodes': {}, 'playbackConfig': {'speed': 1},
            'layout': mosaic}


#: The shipped layout files (config/foxglove/): the paper arm's, and one per URDF arm shipped
#: by name (``layout_file``).
LAYOUT_DIR = 'config/foxglove'
LAYOUT_ROBOTS = ('ur5', 'panda')


def layout_file(robot: Optional[str] = None) -> str:
    """
    Return the shipped layout file of an arm, relative to the package.

    ``nnftsmc_layout.json`` for the paper arm (None, '' or 'paper_arm'),
    ``nnftsmc_layout_<robot>.json`` for ur5 and panda; another arm has none (ValueError:
    ``python -m nnftsmc_ros.ros.foxglove_channels ROBOT`` writes one).
    """
    if robot in (None, '', 'paper_arm'):
        return f'{LAYOUT_DIR}/nnftsmc_layout.json'
    if robot in LAYOUT_ROBOTS:
        return f'{LAYOUT_DIR}/nnftsmc_layout_{robot}.json'
    raise ValueError(f'no Foxglove layout is shipped for {robot!r}: write one with python -m '
                     f'nnftsmc_ros.ros.foxglove_channels {robot} > layout.json')


def layout_hint(robot: Optional[str] = None) -> str:
    """Return which layout to import for an arm: its shipped file, else how to write one."""
    try:
        return layout_file(robot)
    except ValueError:
        return f'the layout of python -m nnftsmc_ros.ros.foxglove_channels {robot}'


def robot_joint_names(robot: Optional[str]) -> Tuple[str, ...]:
    """Return the joint names of an arm: the paper arm's, or its URDF model's (pinocchio)."""
    if robot in (None, '', 'paper_arm'):
        return tuple(JOINT_NAMES)
    from ..arm.urdf_model import UrdfModel
    return tuple(UrdfModel.load(robot).joint_names)


def main(argv=None) -> int:
    """Print the layout of an arm (paper_arm, ur5, panda, kinova or a URDF path) as JSON."""
    import json
    import sys
    args = sys.argv[1:] if argv is None else list(argv)
    if len(args) > 1:
        sys.stderr.write('usage: python -m nnftsmc_ros.ros.foxglove_channels [ROBOT]\n')
        return 2
    try:
        names = robot_joint_names(args[0] if args else None)
    except ValueError as exc:  # RobotModelError: one line naming the problem
        sys.stderr.write(f'foxglove_channels: error: {exc}\n')
        return 1
    print(json.dumps(build_layout(names), indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
