"""
Start the nodes of the graph as separate processes with the package's config files.

What a launch file would do, for a pip-only ROS 2 (no ``ros2 launch``)::

    bringup                                   # arm_sim (lockstep), controller, trainer
    bringup --law tsmc --mode realtime --no-trainer
    bringup --record --output runs/my_bag     # + recorder writing a rosbag2 MCAP bag
    bringup --scenario my.yaml --param controller:max_state_age:=0.1
    bringup --dry-run                         # print the commands, start nothing

Each node is started as ``ros2 run`` would (the installed executable next to this one,
else this Python with the package's ``main``), with ``--ros-args --params-file
<config>/<node>.yaml`` when that file exists (installed ``share/nnftsmc_ros/config`` or the
source ``config/``) and ``-p`` overrides.  Output lines are prefixed ``[node]``.
Ctrl-C or SIGTERM stops all nodes (SIGINT, then SIGTERM, then SIGKILL after timeouts).
If a node exits by itself, the others are stopped: exit code 0 if it exited with 0 (e.g.
``exit_on_done``), else 1 with a message naming it.
"""

import argparse
import importlib.util
import os
import signal
import sys
import threading
import time
from typing import Dict, List, Optional, Tuple

from nnftsmc_ros.tools.procs import describe_returncode, ProcessGroup

PACKAGE = 'nnftsmc_ros'
#: The nodes bringup can start, in start order, and the module holding each ``main``.
NODE_MODULES = {
    'arm_sim': 'nnftsmc_ros.nodes.arm_sim',
    'controller': 'nnftsmc_ros.nodes.controller',
    'trainer': 'nnftsmc_ros.nodes.trainer',
    'recorder': 'nnftsmc_ros.nodes.recorder',
    'composed': 'nnftsmc_ros.nodes.composed',
}
#: With --composed, the nodes that run inside the one ``composed`` process.
COMPOSED_NODES = ('recorder', 'arm_sim', 'controller')
LAWS = ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc', 'ddpg_nnftsmc')
MODES = ('lockstep', 'realtime')
#: With --record, arm_sim's start gate waits for the recorder's subscriptions to these
#: (those the graph publishes), so that the bag holds every message from tick 0.
RECORD_GATE = ['/joint_states', '/clock', '/effort_controller/commands', '/reference',
               '/controller/state']
#: With --record, the loop topics' publisher history depth (``publisher_depth``).
RECORD_PUBLISHER_DEPTH = 1000


class BringupError(Exception):
    """A bad bringup request (printed without a traceback, exit code 2)."""


def package_root() -> str:
    """Return the directory that holds the ``nnftsmc_ros`` Python package in use."""
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def config_dirs() -> List[str]:
    """
    Return the candidate config directories, most specific first.

    ``share/nnftsmc_ros/config`` of the install prefix of the package in use
    (``<prefix>/lib/pythonX.Y/site-packages``), the source tree's ``config/`` when running
    from it, then ``share/nnftsmc_ros/config`` of every AMENT_PREFIX_PATH entry.
    """
    root = package_root()
    # <prefix>/lib/python3.X/site-packages -> <prefix>
    prefix = os.path.dirname(os.path.dirname(os.path.dirname(root)))
    candidates = [os.path.join(prefix, 'share', PACKAGE, 'config')]
    if os.path.isfile(os.path.join(root, 'package.xml')):  # running from the source tree
        candidates.append(os.path.join(root, 'config'))
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(os.path.join(prefix, 'share', PACKAGE, 'config'))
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
            raise BringupError(f'config directory {explicit!r} does not exist')
        return os.path.abspath(explicit)
    for path in config_dirs():
        if os.path.isdir(path):
            return path
    return None


def node_command(name: str, python: Optional[str] = None) -> List[str]:
    """
    Return the command that runs node ``name`` as ``ros2 run nnftsmc_ros <name>`` would.

    The installed executable ``lib/nnftsmc_ros/<name>`` next to the running bringup when
    there is one, else ``python -c 'from <module> import main; ...'`` with this Python.
    Raises BringupError when neither exists.
    """
    here = os.path.dirname(os.path.abspath(sys.argv[0] or ''))
    if os.path.basename(here) == PACKAGE:
        candidate = os.path.join(here, name)
        if os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return [candidate]
    module = NODE_MODULES[name]
    try:
        found = importlib.util.find_spec(module) is not None
    except ImportError:
        found = False
    if not found:
        hint = '; use --no-trainer' if name == 'trainer' else ''
        raise BringupError(f'node {name!r} is not available: no executable next to bringup '
                           f'and no module {module}{hint}')
    code = f'import sys; from {module} import main; sys.exit(main())'
    return [python or sys.executable, '-c', code]


def parse_param(text: str) -> Tuple[str, str, str]:
    """Split ``node:name:=value`` into (node, name, value); raise BringupError."""
    head, sep, value = text.partition(':=')
    node, colon, name = head.partition(':')
    if not sep or not colon or not node or not name:
        raise BringupError(f'--param {text!r} is not of the form node:name:=value')
    if node not in NODE_MODULES:
        raise BringupError(f'--param {text!r}: unknown node {node!r} (one of '
                           f'{", ".join(NODE_MODULES)})')
    return node, name, value


def plan(args) -> List[Tuple[str, List[str]]]:
    """Return ``[(node, command)]`` for the requested graph, in start order."""
    config = find_config_dir(args.config_dir)
    overrides: Dict[str, List[Tuple[str, str]]] = {n: [] for n in NODE_MODULES}
    overrides['arm_sim'].append(('mode', args.mode))
    if args.law:
        overrides['controller'].append(('control_law', args.law))
    if args.scenario:
        scenario = os.path.abspath(args.scenario)
        if not os.path.isfile(scenario):
            raise BringupError(f'scenario file {args.scenario!r} does not exist')
        for node in ('arm_sim', 'controller', 'trainer'):
            overrides[node].append(('scenario_file', scenario))
    if args.record and args.output:
        overrides['recorder'].append(('output', os.path.abspath(args.output)))
    user = [parse_param(text) for text in args.param or []]
    if args.record:
        gate = record_gate(user)
        overrides['arm_sim'].append(
            ('start_requires_subscribers', '[' + ', '.join(gate) + ']'))
        overrides['arm_sim'].append(('start_gate_timeout', repr(float(args.record_wait))))
        # Deep publisher histories: a recorder that falls behind for a moment loses nothing.
        for node in ('arm_sim', 'controller'):
            overrides[node].append(('publisher_depth', str(RECORD_PUBLISHER_DEPTH)))
    for node, name, value in user:
        overrides[node].append((name, value))
    # The recorder first, so that it is subscribed as early as possible.
    nodes = ['recorder'] if args.record else []
    nodes += ['arm_sim', 'controller']
    if not args.no_trainer:
        nodes.append('trainer')
    result = []
    if getattr(args, 'composed', False):
        # One process for the loop (and the recorder): each node's params file and
        # overrides, addressed to it by name (-p node:name:=value).
        members = [n for n in nodes if n in COMPOSED_NODES]
        command = node_command('composed') + (['--record'] if 'recorder' in members else [])
        ros_args = []
        for node in members:
            params_file = os.path.join(config, f'{node}.yaml') if config else None
            if params_file and os.path.isfile(params_file):
                ros_args += ['--params-file', params_file]
            for name, value in overrides[node]:
                ros_args += ['-p', f'{node}:{name}:={value}']
        result.append(('composed', command + (['--ros-args'] + ros_args if ros_args else [])))
        nodes = [n for n in nodes if n not in COMPOSED_NODES]
    for node in nodes:
        command = node_command(node)
        ros_args = []
        params_file = os.path.join(config, f'{node}.yaml') if config else None
        if params_file and os.path.isfile(params_file):
            ros_args += ['--params-file', params_file]
        for name, value in overrides[node]:
            ros_args += ['-p', f'{name}:={value}']
        if ros_args:
            command += ['--ros-args'] + ros_args
        result.append((node, command))
    return result


def record_gate(user_params: List[Tuple[str, str, str]],
                recorder: str = 'recorder') -> List[str]:
    """
    Return arm_sim's ``start_requires_subscribers`` for --record: ``TOPIC@recorder`` entries.

    The topics of :data:`RECORD_GATE` the controller publishes (``/reference`` and
    ``~/state`` unless turned off by ``--param``), and ``/ddpg/transitions`` with
    ``learn_online``.
    """
    ctl = {name: value.strip().lower() for node, name, value in user_params
           if node == 'controller'}
    topics = [t for t in RECORD_GATE
              if not (t == '/reference' and ctl.get('publish_reference') == 'false')
              and not (t == '/controller/state' and ctl.get('publish_state') == 'false')]
    if ctl.get('learn_online') == 'true':
        topics.append('/ddpg/transitions')
    return [f'{t}@{recorder}' for t in topics]


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``bringup``."""
    parser = argparse.ArgumentParser(
        prog='bringup', description='Start the nnftsmc_ros graph (arm_sim, controller, '
        'trainer, optional recorder) with the package config files, as a launch file would.')
    parser.add_argument('--law', choices=LAWS, default='ddpg_nnftsmc',
                        help='controller control_law (default ddpg_nnftsmc)')
    parser.add_argument('--mode', choices=MODES, default='lockstep',
                        help='arm_sim mode (default lockstep)')
    parser.add_argument('--record', action='store_true', help='also start the recorder')
    parser.add_argument('--output', default=None, metavar='DIR',
                        help='with --record: the bag directory (default: the recorder default, '
                        'rosbag2_<date>-<time> in the working directory)')
    parser.add_argument('--record-wait', type=float, default=15.0, metavar='S',
                        help='with --record: arm_sim waits up to S s for the recorder to '
                        'subscribe to the loop topics before tick 0 (start_gate_timeout)')
    parser.add_argument('--no-trainer', action='store_true', help="don't start the trainer")
    parser.add_argument('--composed', action='store_true',
                        help='run arm_sim, controller (and the recorder) as nodes of one '
                        '"composed" process (the trainer stays a process of its own)')
    parser.add_argument('--scenario', default=None, metavar='FILE',
                        help='scenario file for arm_sim, controller and trainer')
    parser.add_argument('--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                        help='parameter override for one node (repeatable), e.g. '
                        'arm_sim:exit_on_done:=true')
    parser.add_argument('--config-dir', default=None, metavar='DIR',
                        help='directory of the <node>.yaml params files (default: installed '
                        'share/nnftsmc_ros/config, else the source config/)')
    parser.add_argument('--log-dir', default=None, metavar='DIR',
                        help='also write the output of each node to DIR/<node>.log')
    parser.add_argument('--sigint-timeout', type=float, default=5.0, metavar='S',
                        help='seconds after SIGINT before SIGTERM (default 5)')
    parser.add_argument('--sigterm-timeout', type=float, default=3.0, metavar='S',
                        help='seconds after SIGTERM before SIGKILL (default 3)')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the commands and exit without starting anything')
    return parser


def _say(text: str):
    sys.stdout.write(f'[bringup] {text}\n')
    sys.stdout.flush()


def run(args) -> int:
    """Start the planned nodes, wait, stop them all; return the exit code."""
    if args.output and not args.record:
        raise BringupError('--output needs --record')
    commands = plan(args)
    if args.dry_run:
        for node, command in commands:
            sys.stdout.write(f'{node}: {" ".join(_quote(c) for c in command)}\n')
        return 0
    # Children started with this Python must import this same nnftsmc_ros package.
    path = os.environ.get('PYTHONPATH', '')
    child_env = {'PYTHONPATH': package_root() + (os.pathsep + path if path else ''),
                 'PYTHONUNBUFFERED': '1'}
    stop = threading.Event()
    received = []

    def on_signal(signum, _frame):
        received.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    group = ProcessGroup(log_dir=args.log_dir, sigint_timeout=args.sigint_timeout,
                         sigterm_timeout=args.sigterm_timeout)
    code = 0
    try:
        for node, command in commands:
            if stop.is_set():
                break
            child = group.start(node, command, env=child_env)
            _say(f'started {node} (pid {child.pid})')
        first = None
        while not stop.is_set():
            first = group.wait_any(timeout=0.5, stop_event=stop)
            if first is not None:
                break
        if first is not None:
            status = first.returncode
            if status == 0:
                _say(f'{first.name} finished ({describe_returncode(status)}); '
                     'stopping the other nodes')
            else:
                code = 1
                _say(f'error: {first.name} died ({describe_returncode(status)}); '
                     'stopping the other nodes')
                for line in list(first.tail)[-5:]:
                    _say(f'  {first.name}: {line}')
        else:
            name = signal.Signals(received[0]).name if received else 'stop'
            _say(f'{name}: stopping all nodes')
    finally:
        # A second Ctrl-C while stopping must not abandon the children.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        started = time.monotonic()
        codes = group.stop_all()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    summary = ', '.join(f'{n}: {describe_returncode(c)}' for n, c in codes.items())
    _say(f'all nodes stopped in {time.monotonic() - started:.1f} s ({summary})')
    return code


def _quote(text: str) -> str:
    if text and all(c.isalnum() or c in '/._-:=,+@%' for c in text):
        return text
    return "'" + text.replace("'", "'\\''") + "'"


def main(args: Optional[List[str]] = None) -> int:
    """Run ``bringup``; return the exit code (0 ok, 1 a node died, 2 bad request)."""
    parsed = build_parser().parse_args(args)
    try:
        return run(parsed)
    except BringupError as err:
        sys.stderr.write(f'bringup: error: {err}\n')
        return 2
    except OSError as err:
        sys.stderr.write(f'bringup: error: cannot start a node: {err}\n')
        return 1


if __name__ == '__main__':
    sys.exit(main())
