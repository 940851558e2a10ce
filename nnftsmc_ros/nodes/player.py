"""
The ``player`` node: replay a rosbag2 MCAP bag on its original topics, types and timing.

The node takes these ROS parameters.

- ``bag`` (string, required): bag directory or a single .mcap (written by the recorder, by
  ``ros2 bag record -s mcap`` or by rosbags); metadata.yaml is optional.
- ``rate`` (float, default 1.0): playback speed factor (2.0 = twice as fast).
- ``start_offset`` (float, s, default 0.0): skip the first seconds of the bag.
- ``loop`` (bool, default false): start again at the end.
- ``topics`` (string[], default [] = all): play only these bag topics.
- ``remap`` (string[], default []): ``'/from:=/to'`` entries renaming bag topics
  (``--ros-args -r`` remapping also applies).
- ``clock`` (bool, default false): publish ``/clock`` (rosgraph_msgs/Clock) with the bag
  time, at ``clock_frequency`` (float, Hz, default 40.0).
- ``delay`` (float, s, default 0.0): wait after creating the publishers (discovery) before
  playing.
- ``qos_depth`` (int, messages, default 100): publisher history depth.
- ``namespace`` (string, default ''): play every topic (and ``/clock``) under this namespace,
  e.g. ``/replay``: ``/joint_states`` -> ``/replay/joint_states``, beside a live graph.
- ``force`` (bool, default false): play even on topics a live node publishes (a warning).
- ``graph_wait`` (float, s, default 2.0): how long to look for live publishers (discovery)
  before playing; while playing it looks again every 0.2 s and stops (exit 1) when one
  appears.

Messages are published serialized, as recorded; the log (receive) times set the timing.
A truncated or corrupt bag plays what can be read; what could not is logged at the end.

A live graph is not fed by mistake: when another node already publishes on a topic the
player would play (e.g. a running arm_sim on ``/joint_states`` and ``/clock``), the player
refuses to start (exit 1, one line naming the topics and their publishers), because its
messages would reach the live subscribers (the controller takes replayed states as its
own).  Play beside it with ``namespace`` or ``remap``, or over it with ``force:=true``.
"""

import sys
import threading
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..bags import BagError, BagReader
from ..names import CLOCK_TOPIC
from ..ros.messages import import_message_class, string_list
from ..ros.runtime import run_main


def parse_remaps(entries):
    """
    Return ({from: to}, [bad entries]) for ``'/from:=/to'`` strings.

    Names without a leading slash are made absolute.
    """
    remaps = {}
    bad = []
    for entry in string_list(entries):
        source, sep, target = entry.partition(':=')
        source, target = source.strip(), target.strip()
        if not sep or not source or not target:
            bad.append(entry)
            continue
        remaps['/' + source.lstrip('/')] = '/' + target.lstrip('/')
    return remaps, bad


#: s between two looks for live publishers while playing.
LIVE_CHECK_PERIOD = 0.2


def namespaced(topic: str, namespace: str) -> str:
    """Return ``topic`` under ``namespace`` ('' or '/': unchanged); both made absolute."""
    topic = '/' + topic.lstrip('/')
    namespace = namespace.strip().strip('/')
    return f'/{namespace}{topic}' if namespace else topic


def live_conflicts(publishers):
    """
    Return the message of a refusal to play into a live graph, or '' when there is none.

    ``publishers`` maps each topic the player would publish on to the fully qualified names
    of the other nodes publishing there (the graph API's publisher info).
    """
    busy = {topic: sorted(set(names)) for topic, names in sorted(publishers.items()) if names}
    if not busy:
        return ''
    listed = ', '.join(f'{topic} (published by {", ".join(names)})'
                       for topic, names in busy.items())
    return (f'a live graph publishes on {listed}: the replayed messages would reach its '
            'subscribers (a running controller takes them as its own states). Play beside '
            'it under a namespace (-p namespace:=/replay), remap the topics (-p remap:='
            '"[/joint_states:=/replay/joint_states]"), or play anyway with -p force:=true')


def publisher_qos(offered, depth: int) -> QoSProfile:
    """Return a publisher QoS reproducing the recorded offers (reliability, durability)."""
    reliable = True
    transient = False
    if offered:
        reliable = all(p.get('reliability') != 'best_effort' for p in offered)
        transient = all(p.get('durability') == 'transient_local' for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, int(depth)),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))


#: How far (ns) the bag's declared start may lie before its first message read: messages
#: of a chunk are sorted, chunks of one file nearly so.
START_SLACK_NS = 1_000_000_000


class Player(Node):
    """Replay a bag; see the module docstring for the parameters."""

    NODE_NAME = 'player'
    START_ERRORS = (BagError,)

    def __init__(self, **kwargs):
        """Open the bag and create one publisher per played topic (raises BagError)."""
        super().__init__('player', **kwargs)
        dynamic = ParameterDescriptor(dynamic_typing=True)
        self.declare_parameter('bag', '')
        self.declare_parameter('rate', 1.0)
        self.declare_parameter('start_offset', 0.0)
        self.declare_parameter('loop', False)
        self.declare_parameter('topics', [], dynamic)
        self.declare_parameter('remap', [], dynamic)
        self.declare_parameter('clock', False)
        self.declare_parameter('clock_frequency', 40.0)
        self.declare_parameter('delay', 0.0)
        self.declare_parameter('qos_depth', 100)
        self.declare_parameter('namespace', '')
        self.declare_parameter('force', False)
        self.declare_parameter('graph_wait', 2.0)
        param = self.get_parameter
        path = param('bag').value
        if not path:
            raise BagError('parameter "bag" (bag directory or .mcap file) is required')
        self.rate = float(param('rate').value)
        if not self.rate > 0:
            raise BagError(f'rate {self.rate} must be > 0')
        self.start_offset = max(0.0, float(param('start_offset').value))
        self.loop = bool(param('loop').value)
        self.clock_enabled = bool(param('clock').value)
        self.clock_period = 1.0 / max(1e-3, float(param('clock_frequency').value))
        self.delay = max(0.0, float(param('delay').value))
        depth = int(param('qos_depth').value)
        wanted = set(string_list(param('topics').value))
        self.remaps, bad = parse_remaps(param('remap').value)
        for entry in bad:
            self.get_logger().warning(f'ignoring remap {entry!r}: expected "/from:=/to"')
        namespace = str(param('namespace').value or '')
        self.reader = BagReader(path)
        self.publishers_by_topic = {}
        self.counts = {}
        self.skipped_topics = {}
        infos = [info for info in self.reader.topics() if not wanted or info.name in wanted]
        self.targets = {info.name: namespaced(self.remaps.get(info.name, info.name), namespace)
                        for info in infos}
        clock_topic = namespaced(CLOCK_TOPIC, namespace)
        self._refuse_live_graph(
            [t for t in self.targets.values() if t != clock_topic or not self.clock_enabled]
            + ([clock_topic] if self.clock_enabled else []),
            float(param('graph_wait').value), bool(param('force').value))
        for info in infos:
            target = self.targets[info.name]
            if self.clock_enabled and target == clock_topic:
                self.get_logger().warning(
                    'the bag has /clock and clock:=true: playing only the clock of the player')
                continue
            try:
                cls = import_message_class(info.msgtype)
            except ImportError as err:
                self.skipped_topics[info.name] = str(err)
                self.get_logger().warning(f'cannot play {info.name}: {err}')
                continue
            self.publishers_by_topic[info.name] = self.create_publisher(
                cls, target, publisher_qos(info.offered_qos_profiles, depth))
            self.counts[info.name] = 0
        for name in sorted(wanted - set(self.counts) - set(self.skipped_topics)):
            self.get_logger().warning(f'topic {name} is not in the bag')
        self.clock_publisher = (self.create_publisher(Clock, clock_topic, 10)
                                if self.clock_enabled else None)
        self._own = {self.targets[name] for name in self.publishers_by_topic} | (
            {clock_topic} if self.clock_enabled else set())
        self.done = threading.Event()
        self.failure = None
        self.interrupted = False
        self._stop = threading.Event()
        self._thread = None
        self.loops = 0
        extras = ((f', under /{namespace.strip("/")}' if namespace.strip('/') else '')
                  + (', looping' if self.loop else '')
                  + (', publishing /clock' if self.clock_enabled else ''))
        self.get_logger().info(
            f'playing {self.reader.path}: {len(self.publishers_by_topic)} topic(s), '
            f'rate {self.rate}, start offset {self.start_offset} s{extras}')

    def _live_publishers(self, topics):
        """Return ({topic: other publishing nodes}, whether a node is not named yet)."""
        me = self.get_fully_qualified_name()
        found, unnamed = {}, False
        for topic in topics:
            names = []
            for info in self.get_publishers_info_by_topic(topic):
                if info.node_name.startswith('_NODE_NAME_UNKNOWN'):
                    unnamed = True  # the endpoint is discovered before its node's name
                    names.append('a node not yet named')
                    continue
                name = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                if name != me:
                    names.append(name)
            found[topic] = names
        return found, unnamed

    def _refuse_live_graph(self, topics, wait: float, force: bool) -> None:
        """
        Raise BagError when other nodes publish on ``topics`` (unless ``force``: a warning).

        Looks for up to ``wait`` s (discovery), stopping at the first publisher found (once
        its node is named).  The playback looks again (:meth:`_check_live`), for a graph
        discovered later.
        """
        self._guarded = [] if force else list(topics)
        self._next_check = 0.0
        deadline = time.monotonic() + max(0.0, wait)
        while True:
            found, unnamed = self._live_publishers(topics)
            message = live_conflicts(found)
            if (message and not unnamed) or time.monotonic() >= deadline:
                break
            time.sleep(0.05)
        if message and not force:
            raise BagError(f'refusing to play: {message}')
        if message:
            self.get_logger().warning(f'playing anyway (force:=true): {message}')

    def _check_live(self, now: float) -> None:
        """Every :data:`LIVE_CHECK_PERIOD` s: raise BagError if a live node publishes too."""
        if not self._guarded or now < self._next_check:
            return
        self._next_check = now + LIVE_CHECK_PERIOD
        if any(self.count_publishers(topic) > (topic in self._own) for topic in self._guarded):
            message = live_conflicts(self._live_publishers(self._guarded)[0])
            if message:
                raise BagError(f'stopped playing: {message}')

    # -- playback --------------------------------------------------------------------------

    def start(self) -> None:
        """Start playing in a background thread (call once)."""
        self._thread = threading.Thread(target=self._run, name='player', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop playing and wait for the playback thread."""
        if not self.done.is_set():
            self.interrupted = True
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _publish_clock(self, bag_time_ns: int):
        msg = Clock()
        msg.clock.sec = bag_time_ns // 10**9
        msg.clock.nanosec = bag_time_ns % 10**9
        self.clock_publisher.publish(msg)

    def _wait_until(self, target: float, bag_time_at):
        """Sleep until monotonic ``target`` s, publishing /clock on the way; False if stopped."""
        while True:
            now = time.monotonic()
            if self._stop.is_set():
                return False
            if self.clock_publisher is not None and now >= self._next_clock:
                self._publish_clock(bag_time_at(now))
                self._next_clock += self.clock_period
                if self._next_clock < now:
                    self._next_clock = now + self.clock_period
            if now >= target:
                return True
            wake = target
            if self.clock_publisher is not None:
                wake = min(wake, self._next_clock)
            time.sleep(min(max(0.0, wake - now), 0.05))

    def _run(self):
        try:
            if self.delay and self._stop.wait(self.delay):
                return
            start = self.reader.start_time()
            offset_ns = int(self.start_offset * 1e9)
            while not self._stop.is_set():
                self._play_once(start, offset_ns)
                self.loops += 1
                if not self.loop or sum(self.counts.values()) == 0:
                    break
            self._final_report()
        except Exception as err:  # noqa: B902 - report any failure, never hang the node
            self.failure = f'{type(err).__name__}: {err}'
            self.get_logger().error(f'playback failed: {self.failure}')
        finally:
            self.done.set()

    @property
    def stop_requested(self) -> bool:
        """Tell the spin loop that the playback ended."""
        return self.done.is_set()

    def on_exit(self) -> None:
        """Stop the playback thread when the program stops."""
        self.stop()

    @property
    def exit_code(self) -> int:
        """Return 1 when the playback failed or nothing could be played, else 0."""
        if self.failure or (not self.interrupted and not sum(self.counts.values())):
            return 1
        return 0

    def _play_once(self, start, offset_ns):
        """
        Play the bag once; the wall clock starts at the first message read.

        ``start``: the bag's start (ns, metadata.yaml or the chunk headers); one that is not
        within :data:`START_SLACK_NS` before the bag's first message (``starting_time: 0``,
        a damaged header) is replaced by that message's log time, so the player never
        sleeps for the gap.
        """
        base = None
        wall0 = None
        rate = self.rate
        publishers = self.publishers_by_topic

        def bag_time_at(now):
            return int(base + (now - wall0) * rate * 1e9)

        if not publishers:
            return
        first = True
        for message in self.reader.messages():  # all topics: the first one checks ``start``
            if first:
                first = False
                if start is None or not 0 <= message.log_time - start <= START_SLACK_NS:
                    if start is not None:
                        self.get_logger().warning(
                            f'the bag says it starts at {start} ns, its first message is at '
                            f'{message.log_time} ns: timing from the first message')
                    start = message.log_time
                base = start + offset_ns
            if message.topic not in publishers:
                continue
            relative = message.log_time - base
            if relative < 0:
                continue
            if wall0 is None:
                # Opening the file and decoding the first chunk is done: start the clock now.
                wall0 = time.monotonic()
                self._next_clock = wall0
            if not self._wait_until(wall0 + relative / (rate * 1e9), bag_time_at):
                return
            self._check_live(time.monotonic())
            publishers[message.topic].publish(message.data)
            self.counts[message.topic] += 1

    def _final_report(self):
        report = self.reader.report
        total = sum(self.counts.values())
        per_topic = ', '.join(f'{self.targets.get(k, k)}: {v}'
                              for k, v in sorted(self.counts.items()))
        self.get_logger().info(f'played {total} messages ({per_topic or "none"})'
                               + (f' in {self.loops} loops' if self.loops > 1 else ''))
        if not report.ok:
            self.get_logger().warning(f'the bag is damaged: {report.summary()}')
        for name, reason in self.skipped_topics.items():
            self.get_logger().warning(f'not played: {name} ({reason})')


def main(args=None):
    """
    Play the bag once (or until interrupted when looping); return the exit code.

    0: played (a damaged bag as far as it could be read, with a warning); 1: the bag could
    not be opened, the playback failed, or nothing could be played.
    """
    return run_main(Player, args, on_start=Player.start)


if __name__ == '__main__':
    sys.exit(main())
