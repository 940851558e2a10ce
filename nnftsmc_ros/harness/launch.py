"""
The one launcher: how every tool and test starts the package's nodes as processes.

What a launch file does, for a pip-only ROS 2 (no ``ros2 launch``), in one place:

- **argv** of a node (:func:`node_command`): as ``ros2 run nnftsmc_ros <node>`` would, the
  installed executable ``<prefix>/lib/nnftsmc_ros/<node>`` of the package in use (or of the
  source tree's colcon ``install/nnftsmc_ros``), else ``python -m nnftsmc_ros.nodes.<node>``
  with this Python;
- **environment** (:func:`ros_environment`): the PYTHONPATH that executable needs (what
  ``source install/setup.bash`` would add), and for the runners and tests a private DDS world
  (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a ``ROS_DOMAIN_ID`` of their own unless one is
  set);
- **parameters**: the package's params files (:func:`find_config_dir`,
  :func:`params_file`), generated params files (:func:`write_params_file`) and ``-p`` /
  ``-r`` overrides (:func:`ros_args`, :func:`parse_param`);
- **record gates** (:func:`record_gate`): which topics a recorder must be subscribed to
  before arm_sim's start gate opens, so that a bag holds every message from tick 0;
- **process groups** (:func:`start_node`): a node started as a named child of a
  :class:`nnftsmc_ros.harness.procs.ProcessGroup` (the process primitive: prefixed output,
  SIGINT -> SIGTERM -> SIGKILL stop, children die with their parent).
"""

import os
import sys
from typing import Dict, Iterable, List, Mapping, NamedTuple, Optional, Sequence, Tuple

from nnftsmc_ros.harness.procs import Child, ProcessGroup
from nnftsmc_ros.names import (ARM_SIM_NODE, CONTROLLER_NODE, CONTROLLER_STATE_TOPIC,
                               FOXGLOVE_NODE, GRAPH_TOPICS, PLAYER_NODE, RECORD_GATE,
                               RECORDER_NODE, REFERENCE_TOPIC, TRAINER_NODE,
                               TRANSITIONS_TOPIC)

__all__ = ['LaunchError', 'NodeCommand', 'NODE_MODULES', 'RECORD_PUBLISHER_DEPTH',
           'config_dirs', 'find_config_dir', 'format_value', 'gate_entries', 'install_prefix',
           'isolate_this_process',
           'node_command', 'package_root', 'params_file', 'parse_param', 'record_gate',
           'ros_args', 'ros_environment', 'start_node', 'truthy', 'write_params_file']

PACKAGE = 'nnftsmc_ros'
#: The package's nodes, in bringup's start order, and the module holding each ``main``.
NODE_MODULES = {
    ARM_SIM_NODE: 'nnftsmc_ros.nodes.arm_sim',
    CONTROLLER_NODE: 'nnftsmc_ros.nodes.controller',
    TRAINER_NODE: 'nnftsmc_ros.nodes.trainer',
    RECORDER_NODE: 'nnftsmc_ros.nodes.recorder',
    PLAYER_NODE: 'nnftsmc_ros.nodes.player',
    FOXGLOVE_NODE: 'nnftsmc_ros.nodes.foxglove_bridge',
    'composed': 'nnftsmc_ros.nodes.composed',
}
#: With a recorder, the loop topics' publisher history depth (``publisher_depth``), so that
#: a recorder that falls behind for a moment loses nothing.
RECORD_PUBLISHER_DEPTH = 1000


class LaunchError(Exception):
    """A node that cannot be started as asked (a one-line reason)."""


class NodeCommand(NamedTuple):
    """The argv of a node and the environment entries it needs on top of the caller's."""

    argv: List[str]
    env: Dict[str, str]


# -- where the package is --------------------------------------------------------------------


def package_root() -> str:
    """Return the directory that holds the ``nnftsmc_ros`` Python package in use."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _site_packages(prefix: str) -> str:
    version = f'python{sys.version_info[0]}.{sys.version_info[1]}'
    return os.path.join(prefix, 'lib', version, 'site-packages')


def install_prefix() -> Optional[str]:
    """
    Return the install prefix whose executables start the nodes, or None.

    The prefix of the package in use when it is installed (``<prefix>/lib/pythonX.Y/
    site-packages/nnftsmc_ros``), else the source tree's colcon ``install/nnftsmc_ros``
    when it was built; None when neither has ``lib/nnftsmc_ros``.
    """
    root = package_root()
    candidates = []
    if os.path.basename(root) == 'site-packages':
        candidates.append(os.path.dirname(os.path.dirname(os.path.dirname(root))))
    candidates.append(os.path.join(root, 'install', PACKAGE))
    for prefix in candidates:
        if os.path.isdir(os.path.join(prefix, 'lib', PACKAGE)):
            return os.path.abspath(prefix)
    return None


def node_command(node: str, python: Optional[str] = None) -> NodeCommand:
    """
    Return how to start ``node`` (a key of :data:`NODE_MODULES`) as ``ros2 run`` would.

    The executable ``lib/nnftsmc_ros/<node>`` of :func:`install_prefix` with that prefix's
    site-packages on PYTHONPATH; without one, ``python -m <module>`` (this Python, or
    ``python``) with the package in use on PYTHONPATH.  Raises LaunchError for an unknown
    node or one that exists nowhere.
    """
    if node not in NODE_MODULES:
        raise LaunchError(f'unknown node {node!r} (one of {", ".join(NODE_MODULES)})')
    prefix = install_prefix()
    if prefix is not None:
        exe = os.path.join(prefix, 'lib', PACKAGE, node)
        if os.path.isfile(exe) and os.access(exe, os.X_OK):
            return NodeCommand([exe], {'PYTHONPATH': _site_packages(prefix)})
    module = NODE_MODULES[node]
    path = os.path.join(package_root(), *module.split('.')) + '.py'
    if not os.path.isfile(path):
        raise LaunchError(f'node {node!r} is not available: no executable '
                          f'lib/{PACKAGE}/{node} and no module {module}')
    return NodeCommand([python or sys.executable, '-m', module], {'PYTHONPATH': package_root()})


def ros_environment(extra: Optional[Mapping[str, str]] = None, isolate: bool = True,
                    base: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
    """
    Return the full environment of a node process.

    ``base`` (default os.environ) with ``PYTHONUNBUFFERED=1`` and ``extra`` (a PYTHONPATH in
    it goes before the inherited one).  ``isolate``: a private DDS world for runners and
    tests, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``ROS_DOMAIN_ID`` 100-199 from
    the caller's pid, each kept if already set; bringup passes False, so that its graph is
    on the user's own domain.
    """
    env = dict(os.environ if base is None else base)
    if isolate:
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
    env['PYTHONUNBUFFERED'] = '1'
    for key, value in (extra or {}).items():
        if key == 'PYTHONPATH' and env.get('PYTHONPATH'):
            parts = env['PYTHONPATH'].split(os.pathsep)
            value = os.pathsep.join([value] + [p for p in parts if p != value])
        env[key] = str(value)
    return env


def isolate_this_process() -> Dict[str, str]:
    """
    Put this process in the private DDS world its isolated children get; return the values.

    ``os.environ`` gets the defaults of :func:`ros_environment` (kept if set), so that an
    in-process rclpy node of a runner talks to the nodes it started.
    """
    env = ros_environment()
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        os.environ.setdefault(key, env[key])
    return {key: os.environ[key] for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')}


# -- parameters ------------------------------------------------------------------------------


def config_dirs() -> List[str]:
    """
    Return the candidate config directories, most specific first.

    ``share/nnftsmc_ros/config`` of the install prefix of the package in use
    (``<prefix>/lib/pythonX.Y/site-packages``), the source tree's ``config/`` when running
    from it, then ``share/nnftsmc_ros/config`` of every AMENT_PREFIX_PATH entry.
    """
    root = package_root()
    prefix = os.path.dirname(os.path.dirname(os.path.dirname(root)))
    candidates = [os.path.join(prefix, 'share', PACKAGE, 'config')]
    if os.path.isfile(os.path.join(root, 'package.xml')):  # running from the source tree
        candidates.append(os.path.join(root, 'config'))
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry:
            candidates.append(os.path.join(entry, 'share', PACKAGE, 'config'))
    result = []
    for path in candidates:
        path = os.path.abspath(path)
        if path not in result:
            result.append(path)
    return result


def find_config_dir(explicit: Optional[str] = None) -> Optional[str]:
    """Return the first existing config directory (``explicit`` if given), or None."""
    if explicit:
        if not os.path.isdir(explicit):
            raise LaunchError(f'config directory {explicit!r} does not exist')
        return os.path.abspath(explicit)
    for path in config_dirs():
        if os.path.isdir(path):
            return path
    return None


def params_file(node: str, config_dir: Optional[str]) -> Optional[str]:
    """Return ``<config_dir>/<node>.yaml`` when it exists, else None."""
    if not config_dir:
        return None
    path = os.path.join(config_dir, f'{node}.yaml')
    return path if os.path.isfile(path) else None


def format_value(value) -> str:
    """Return ``value`` as the text of a ``-p name:=value`` override (YAML, as rcl reads it)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(format_value(v) for v in value) + ']'
    return str(value)


def truthy(value) -> bool:
    """Return a boolean parameter's value from a bool or the text of an override."""
    if isinstance(value, str):
        return value.strip().lower() in ('true', 'yes', 'on', '1')
    return bool(value)


def parse_param(text: str, nodes: Iterable[str] = NODE_MODULES) -> Tuple[str, str, str]:
    """Split ``node:name:=value`` into (node, name, value); raise LaunchError."""
    nodes = list(nodes)
    head, sep, value = text.partition(':=')
    node, colon, name = head.partition(':')
    if not sep or not colon or not node or not name:
        raise LaunchError(f'--param {text!r} is not of the form node:name:=value')
    if node not in nodes:
        raise LaunchError(f'--param {text!r}: unknown node {node!r} (one of '
                          f'{", ".join(nodes)})')
    return node, name, value


def ros_args(params_files: Sequence[str] = (), params: Iterable[Tuple[str, object]] = (),
             remaps: Iterable[Tuple[str, str]] = ()) -> List[str]:
    """
    Return ``--ros-args --params-file F ... -p name:=value ... -r from:=to ...``.

    Empty when there is nothing to pass.  Values go through :func:`format_value`.
    """
    args = []
    for path in params_files:
        if path:
            args += ['--params-file', str(path)]
    for name, value in params:
        args += ['-p', f'{name}:={format_value(value)}']
    for source, target in remaps:
        args += ['-r', f'{source}:={target}']
    return ['--ros-args'] + args if args else []


def write_params_file(path: str, params: Mapping[str, Mapping[str, object]]) -> str:
    """Write ``{node: {name: value}}`` as a ROS params file (``ros__parameters``); return it."""
    import yaml
    data = {node: {'ros__parameters': dict(values)} for node, values in params.items()}
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(data, f)
    return path


# -- record gates ----------------------------------------------------------------------------


def record_gate(controller_params: Optional[Mapping[str, object]] = None,
                recorded: Optional[Iterable[str]] = None) -> List[str]:
    """
    Return the topics a recorder must be subscribed to before arm_sim's tick 0.

    The topics of :data:`nnftsmc_ros.names.RECORD_GATE` the graph will publish: the
    controller's ``/reference`` and ``~/state`` unless ``controller_params`` turn them off
    (``publish_reference`` / ``publish_state`` false, bools or override text), and
    ``/ddpg/transitions`` with ``learn_online``; only those in ``recorded`` when given (the
    latched ``/arm_sim/done`` needs no gate).
    """
    ctl = dict(controller_params or {})
    topics = [t for t in RECORD_GATE
              if not (t == REFERENCE_TOPIC and not truthy(ctl.get('publish_reference', True)))
              and not (t == CONTROLLER_STATE_TOPIC
                       and not truthy(ctl.get('publish_state', True)))]
    if truthy(ctl.get('learn_online', False)):
        topics.append(TRANSITIONS_TOPIC)
    if recorded is not None:
        recorded = set(recorded)
        topics = [t for t in topics if t in recorded]
    return topics


def gate_entries(topics: Iterable[str], recorder: str = RECORDER_NODE) -> List[str]:
    """Return arm_sim's ``start_requires_subscribers`` entries ``TOPIC@recorder``."""
    return [f'{t}@{recorder}' for t in topics]


def recorded_topics(topics: Optional[Iterable[str]] = None) -> List[str]:
    """Return the topics to record: ``topics`` (made absolute), or every graph topic."""
    chosen = list(topics) if topics else list(GRAPH_TOPICS)
    return ['/' + t.lstrip('/') for t in chosen]


# -- process groups --------------------------------------------------------------------------


def start_node(group: ProcessGroup, name: str, node: Optional[str] = None,
               args: Sequence[str] = (), env: Optional[Mapping[str, str]] = None,
               isolate: bool = True) -> Child:
    """
    Start node ``node`` (default ``name``) as child ``name`` of ``group``; return it.

    ``args``: what follows the argv (e.g. :func:`ros_args`); ``env``: more environment
    entries; ``isolate``: see :func:`ros_environment`.  Raises LaunchError when the node is
    not available, OSError when it cannot be run.
    """
    command = node_command(node or name)
    extra = dict(command.env)
    extra.update(env or {})
    return group.start(name, command.argv + list(args),
                       env=ros_environment(extra, isolate=isolate), inherit_env=False)
