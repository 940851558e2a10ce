"""
Start the nodes of the graph as separate processes with the package's config files.

What a launch file would do, for a pip-only ROS 2 (no ``ros2 launch``)::

    nnftsmc bringup                           # arm_sim (lockstep), controller: ddpg_nnftsmc
                                              # with the shipped checkpoint; errors per episode
    nnftsmc bringup --loop                    # episode after episode (~/reset), live viewing
    nnftsmc bringup --learn-online            # + trainer: live learning, weights back live,
                                              # saved to runs/learn_online_<time>.npz
    nnftsmc bringup --foxglove                # + foxglove_bridge on ws://127.0.0.1:8765
    nnftsmc bringup --law tsmc --mode realtime
    nnftsmc bringup --record --output runs/my_bag   # + recorder writing a rosbag2 MCAP bag
    nnftsmc bringup --scenario my.yaml --param controller:max_state_age:=0.1
    nnftsmc bringup --dry-run                 # print the commands, start nothing

Each node is started by :mod:`nnftsmc_ros.harness.launch` as ``ros2 run`` would (the installed
executable, else this Python with the package's module), with ``--ros-args --params-file
<config>/<node>.yaml`` when that file exists (installed ``share/nnftsmc_ros/config`` or the
source ``config/``) and ``-p`` overrides, on the caller's ROS_DOMAIN_ID.  Output lines are
prefixed ``[node]``.  ``ddpg_nnftsmc`` gets the shipped checkpoint unless ``--checkpoint``
says otherwise (without one it says loudly that the learned part a = 0).  A trainer starts
only when something feeds it: ``learn_online`` (``--learn-online`` or ``--param
controller:learn_online:=true``), or ``--trainer``.  When an episode ends (``/arm_sim/done``)
bringup prints its errors (E_s, E_v per joint, eq. 34, from ``/controller/state``); with
``--loop`` it then resets arm_sim and the controller (``~/reset``) for the next one.
A trainer saves the actors it publishes to ``--checkpoint-out`` (default
``runs/learn_online_<date>-<time>.npz``), ``--record`` writes ``runs/rosbag2_<date>-<time>``
unless ``--output`` says otherwise; bringup says where, and names the controller's checkpoint
with a short SHA-256.
Ctrl-C or SIGTERM stops all nodes (SIGINT, then SIGTERM, then SIGKILL after timeouts);
bringup then exits 130.
If a node exits by itself, the others are stopped: exit code 0 if it exited with 0 (e.g.
``exit_on_done``), else 1 with a message naming it.
"""

import argparse
import os
import signal
import sys
import threading
import time
from typing import Dict, List, Optional, Tuple

from nnftsmc_ros.arm.scenario import load_scenario, resolve_scenario_path
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.harness.launch import (find_config_dir, format_value, gate_entries,
                                        LaunchError, node_command, params_file, parse_param,
                                        record_gate, RECORD_PUBLISHER_DEPTH, ros_args,
                                        ros_environment, truthy)
from nnftsmc_ros.harness.procs import describe_returncode, ProcessGroup
from nnftsmc_ros.learning.compensator import default_checkpoint_path
from nnftsmc_ros.log_text import describe_checkpoint
from nnftsmc_ros.names import (ARM_SIM_NODE, CONTROLLER_NODE, DONE_TOPIC, FOXGLOVE_NODE,
                               JOINT_STATES_TOPIC, MODES, RECORDER_NODE, TRAINER_NODE)

#: The nodes bringup can start, in start order.
NODES = (ARM_SIM_NODE, CONTROLLER_NODE, TRAINER_NODE, RECORDER_NODE, FOXGLOVE_NODE)
#: Where the tools' default outputs go (relative to the working directory).
RUNS_DIR = 'runs'
#: The law bringup runs by default, and the one that takes a checkpoint.
LEARNED_LAW = 'ddpg_nnftsmc'
#: The node bringup runs in-process to report each episode (harness.monitor).
MONITOR_NODE = 'bringup_monitor'
#: With --composed, the nodes that run inside the one ``composed`` process.
COMPOSED_NODES = (RECORDER_NODE, ARM_SIM_NODE, CONTROLLER_NODE)


class BringupError(LaunchError):
    """A bad bringup request (printed without a traceback, exit code 2)."""

    exit_code = 2


class BringupFileError(BringupError):
    """A file named on the command line that is not there (exit code 1, as every verb)."""

    exit_code = 1


def controller_checkpoint(args, user: List[Tuple[str, str, str]]) -> Optional[str]:
    """
    Return the checkpoint the controller gets from bringup, or None (none, or the user's).

    ``ddpg_nnftsmc`` (or ``--checkpoint PATH``): ``--checkpoint`` (``none``: no compensator),
    else the shipped one; a ``--param controller:checkpoint:=...`` wins.
    """
    if any(node == CONTROLLER_NODE and name == 'checkpoint' for node, name, _ in user):
        return None
    if args.checkpoint is not None:
        if args.checkpoint.lower() == 'none':
            return None
        path = os.path.abspath(args.checkpoint)
        if not os.path.isfile(path):
            raise BringupFileError(f'checkpoint file {args.checkpoint!r} does not exist')
        return path
    return default_checkpoint_path() if args.law == LEARNED_LAW else None


def default_outputs(stamp: Optional[str] = None) -> Dict[str, str]:
    """
    Return the default output paths under ``runs/`` (absolute), stamped with the start time.

    ``bag``: the recorder's bag directory of ``--record``; ``checkpoint_out``: where the
    trainer saves the actors it publishes (so that learned weights survive Ctrl-C).
    """
    stamp = stamp or time.strftime('%Y_%m_%d-%H_%M_%S')
    runs = os.path.abspath(RUNS_DIR)
    return {'bag': os.path.join(runs, f'rosbag2_{stamp}'),
            'checkpoint_out': os.path.join(runs, f'learn_online_{stamp}.npz')}


def check_user_params(user: List[Tuple[str, str, str]]):
    """
    Refuse, before any node starts, a ``--param`` value its node would refuse at start.

    The value as rcl reads it (YAML; a malformed one is named), then arm_sim's schema
    (``arm/sim_params.py``) or the controller's (``control/parameters.py``); one line,
    ``bringup: error: --param NODE:NAME:=VALUE: <reason>``, exit code 2, instead of the
    node's error and the stop of the others (9 lines).  Other nodes' values start as given.
    """
    from nnftsmc_ros.arm.sim_params import SPECS
    from nnftsmc_ros.control.parameters import check_given
    from nnftsmc_ros.param_values import check_overrides, cut, override_value
    gains = {}
    for node, name, text in user:
        where = cut(f'--param {node}:{name}:={text}', 120)
        problem = check_overrides(['--ros-args', '-p', f'{name}:={text}'])
        if problem:
            raise BringupError(f'{where}: {problem.split(": ", 1)[-1]}')
        value = override_value(text)
        try:
            if node == ARM_SIM_NODE and name in SPECS:
                SPECS[name].validate(value)
            elif node == CONTROLLER_NODE and '.' in name:
                gains.setdefault(name.split('.')[0], {})[name] = (value, where)
            elif node == CONTROLLER_NODE:
                check_given({name: value})
        except ValueError as exc:
            raise BringupError(f'{where}: {cut(exc)}') from None
    for given in gains.values():  # a law's gains together (a bound may involve several)
        try:
            check_given({name: value for name, (value, _) in given.items()})
        except ValueError as exc:
            where = ', '.join(w for _, w in given.values())
            raise BringupError(f'{cut(where, 120)}: {cut(exc)}') from None


def plan(args) -> List[Tuple[str, List[str]]]:
    """Return ``[(node, command)]`` for the requested graph, in start order."""
    config = find_config_dir(args.config_dir)
    overrides: Dict[str, List[Tuple[str, object]]] = {n: [] for n in NODES}
    overrides[ARM_SIM_NODE].append(('mode', args.mode))
    if args.law:
        overrides[CONTROLLER_NODE].append(('control_law', args.law))
    user = [parse_param(text, NODES) for text in args.param or []]
    check_user_params(user)
    checkpoint = controller_checkpoint(args, user)
    if checkpoint:
        overrides[CONTROLLER_NODE].append(('checkpoint', checkpoint))
    if args.learn_online:
        overrides[CONTROLLER_NODE].append(('learn_online', True))
    if args.scenario:
        scenario = os.path.abspath(resolve_scenario_path(args.scenario))
        if not os.path.isfile(scenario):
            raise BringupFileError(f'scenario file {args.scenario!r} does not exist')
        for node in (ARM_SIM_NODE, CONTROLLER_NODE, TRAINER_NODE):
            overrides[node].append(('scenario_file', scenario))
    defaults = default_outputs()
    if args.record:
        overrides[RECORDER_NODE].append(('output', os.path.abspath(args.output)
                                         if args.output else defaults['bag']))
    controller = dict(overrides[CONTROLLER_NODE])
    controller.update({name: value for node, name, value in user if node == CONTROLLER_NODE})
    learning = truthy(controller.get('learn_online', False))
    trainer = (learning or args.trainer) and not args.no_trainer
    if trainer and checkpoint and not any(node == TRAINER_NODE and name == 'checkpoint_in'
                                          for node, name, _ in user):
        # The trainer starts from the controller's actors (its versions follow them).
        overrides[TRAINER_NODE].append(('checkpoint_in', checkpoint))
    if trainer and not any(node == TRAINER_NODE and name == 'checkpoint_out'
                           for node, name, _ in user):
        # Learned weights survive Ctrl-C: saved at every publication and at the end.
        overrides[TRAINER_NODE].append(('checkpoint_out', os.path.abspath(args.checkpoint_out)
                                        if args.checkpoint_out else defaults['checkpoint_out']))
    elif args.checkpoint_out and not trainer:
        raise BringupError('--checkpoint-out needs a trainer (--learn-online or --trainer)')
    gate = gate_entries(record_gate(controller)) if args.record else []
    if not args.no_report:
        # The monitor takes done only at the end tick of arm_sim's /joint_states (issue 24):
        # tick 0 waits until it is matched to them, so it cannot miss the run.
        gate += gate_entries([JOINT_STATES_TOPIC], MONITOR_NODE)
    if not args.no_report and truthy(controller.get('publish_state', True)):
        # The episode report sees every tick: tick 0 waits until the monitor is matched to
        # the controller's ~/state (it then subscribes to ~/done: harness.monitor).
        gate += gate_entries([DONE_TOPIC], MONITOR_NODE)
    if gate:
        overrides[ARM_SIM_NODE].append(('start_requires_subscribers', gate))
        overrides[ARM_SIM_NODE].append(('start_gate_timeout', float(args.record_wait)))
        # Deep publisher histories: a recorder that falls behind for a moment loses nothing.
        for node in (ARM_SIM_NODE, CONTROLLER_NODE) if args.record else (CONTROLLER_NODE,):
            overrides[node].append(('publisher_depth', RECORD_PUBLISHER_DEPTH))
    if args.foxglove:
        # The 3D view shows the scenario's arm (doc/foxglove.md); -p foxglove_bridge:robot:=
        # overrides it.
        spec = load_scenario(args.scenario).robot
        overrides[FOXGLOVE_NODE].append(('robot', 'paper_arm' if spec is None
                                         else spec.source))
    for node, name, value in user:
        overrides[node].append((name, value))
    # The recorder first, so that it is subscribed as early as possible.
    nodes = [RECORDER_NODE] if args.record else []
    nodes += [ARM_SIM_NODE, CONTROLLER_NODE]
    if trainer:
        nodes.append(TRAINER_NODE)
    if args.foxglove:
        nodes.append(FOXGLOVE_NODE)
    result = []
    if getattr(args, 'composed', False):
        # One process for the loop (and the recorder): each node's params file and
        # overrides, addressed to it by name (-p node:name:=value).
        members = [n for n in nodes if n in COMPOSED_NODES]
        command = node_command('composed').argv + (
            ['--record'] if RECORDER_NODE in members else [])
        extra = []
        for node in members:
            path = params_file(node, config)
            if path:
                extra += ['--params-file', path]
            for name, value in overrides[node]:
                extra += ['-p', f'{node}:{name}:={format_value(value)}']
        result.append(('composed', command + (['--ros-args'] + extra if extra else [])))
        nodes = [n for n in nodes if n not in COMPOSED_NODES]
    for node in nodes:
        try:
            argv = node_command(node).argv
        except LaunchError as err:
            hint = '; use --no-trainer' if node == TRAINER_NODE else ''
            raise BringupError(f'{err}{hint}') from None
        result.append((node, argv + ros_args([params_file(node, config)], overrides[node])))
    return result


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``bringup``."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(
        prog='bringup', formatter_class=HelpFormatter,
        description='Start the nnftsmc_ros graph (arm_sim, controller; a trainer when it '
        'learns online; a recorder with --record) with the package config files, as a '
        'launch file would. Ctrl-C stops every node.')
    parser.add_argument('--law', choices=LAW_NAMES, default=LEARNED_LAW,
                        help='controller control_law')
    parser.add_argument('--checkpoint', default=None, metavar='PATH|none',
                        help='compensator of ddpg_nnftsmc (default: the shipped '
                        'checkpoints/ddpg_compensator.npz; none: a = 0)')
    parser.add_argument('--mode', choices=MODES, default='lockstep', help='arm_sim mode')
    parser.add_argument('--loop', action='store_true',
                        help='when an episode ends, report it and start the next one '
                        '(~/reset services), for live viewing')
    parser.add_argument('--episodes', type=int, default=0, metavar='N',
                        help='with --loop: stop after N episodes (0: until Ctrl-C)')
    parser.add_argument('--no-report', action='store_true',
                        help="don't watch /controller/state for each episode's errors")
    parser.add_argument('--learn-online', action='store_true',
                        help='controller learn_online:=true and a trainer (live learning)')
    parser.add_argument('--trainer', action='store_true',
                        help='start a trainer even without learn_online (e.g. trainer:bags)')
    parser.add_argument('--no-trainer', action='store_true',
                        help="don't start the trainer, even with learn_online")
    parser.add_argument('--checkpoint-out', default=None, metavar='PATH',
                        help='with a trainer: where it saves the actors it publishes (at '
                        'every publication and at Ctrl-C; default: '
                        'runs/learn_online_<date>-<time>.npz)')
    parser.add_argument('--record', action='store_true', help='also start the recorder')
    parser.add_argument('--output', default=None, metavar='DIR',
                        help='with --record: the bag directory (default: '
                        'runs/rosbag2_<date>-<time>)')
    parser.add_argument('--foxglove', action='store_true',
                        help='also start foxglove_bridge (live topics for Foxglove on '
                        'ws://127.0.0.1:8765; --param foxglove_bridge:port:=N)')
    parser.add_argument('--record-wait', type=float, default=15.0, metavar='S',
                        help='arm_sim waits up to S s for the recorder (--record) and the '
                        'episode report to subscribe before tick 0 (start_gate_timeout)')
    parser.add_argument('--composed', action='store_true',
                        help='run arm_sim, controller (and the recorder) as nodes of one '
                        '"composed" process (the trainer stays a process of its own)')
    parser.add_argument('--scenario', default=None, metavar='FILE',
                        help='scenario file for arm_sim, controller and trainer (default: '
                        'the packaged paper_default)')
    parser.add_argument('--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                        help='parameter override for one node (repeatable), e.g. '
                        'arm_sim:exit_on_done:=true')
    parser.add_argument('--config-dir', default=None, metavar='DIR',
                        help='directory of the <node>.yaml params files (default: installed '
                        'share/nnftsmc_ros/config, else the source config/)')
    parser.add_argument('--log-dir', default=None, metavar='DIR',
                        help='also write the output of each node to DIR/<node>.log')
    parser.add_argument('--sigint-timeout', type=float, default=5.0, metavar='S',
                        help='seconds after SIGINT before SIGTERM')
    parser.add_argument('--sigterm-timeout', type=float, default=3.0, metavar='S',
                        help='seconds after SIGTERM before SIGKILL')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the commands and exit without starting anything')
    return parser


def _say(text: str):
    sys.stdout.write(f'[bringup] {text}\n')
    sys.stdout.flush()


def _command_value(command: List[str], name: str) -> Optional[str]:
    """Return the last ``-p name:=value`` of a planned command, or None."""
    value = None
    for arg in command:
        if arg.startswith(name + ':='):
            value = arg[len(name) + 2:]
    return value


def _node_value(commands: Dict[str, List[str]], node: str, name: str) -> Optional[str]:
    """Return the last planned ``-p name:=value`` of ``node``, alone or in ``composed``."""
    if node in commands:
        return _command_value(commands[node], name)
    return _command_value(commands.get('composed', []), f'{node}:{name}')


class EpisodeReporter:
    """Prints each episode's errors; with ``loop``, resets for the next episode."""

    def __init__(self, loop: bool, episodes: int, stop: threading.Event, steps: int,
                 dt: float, state: bool = True):
        """Start the monitor node (rclpy in a context of its own); ``steps`` of ``dt`` s."""
        from nnftsmc_ros.harness.monitor import GraphMonitor
        self.loop, self.episodes, self.stop = loop, episodes, stop
        self.count = 0
        self._early = 0  # the monitor's early done messages said so far
        self.pending = threading.Event()
        self.monitor = GraphMonitor(self._on_done, steps, dt, name=MONITOR_NODE,
                                    wait_for_state=state)

    def _on_done(self, summary):
        from nnftsmc_ros.harness.monitor import format_summary
        self.count += 1
        early = self.monitor.early_at[self._early:]
        self._early += len(early)
        ticks = ', '.join('none yet' if k is None else str(k) for k in early)
        note = (f'; {len(early)} done message(s) came before the end tick (at tick {ticks}) '
                'and waited for it' if early else '')
        _say(f'episode {self.count} done: {format_summary(summary)}{note}')
        if self.loop and (self.episodes <= 0 or self.count < self.episodes):
            self.pending.set()  # reset from the main thread, not the spin thread
        elif self.loop:
            _say(f'{self.count} episodes done (--episodes): stopping')
            self.stop.set()
        else:
            _say('the graph keeps running (latched topics stay); Ctrl-C to stop, --loop for '
                 'episode after episode')

    def poll(self):
        """Reset the graph when an episode ended with --loop (call from the main loop)."""
        if self.pending.is_set():
            self.pending.clear()
            if self.monitor.reset():
                _say(f'episode {self.count + 1}: reset arm_sim and controller')
            else:
                _say('warning: ~/reset did not answer; the next episode may not start')

    def close(self):
        """Stop the monitor node."""
        self.monitor.close()


def run(args) -> int:
    """Start the planned nodes, wait, stop them all; return the exit code."""
    if args.output and not args.record:
        raise BringupError('--output needs --record')
    if args.episodes and not args.loop:
        raise BringupError('--episodes needs --loop')
    commands = plan(args)
    if args.dry_run:
        for node, command in commands:
            sys.stdout.write(f'{node}: {" ".join(_quote(c) for c in command)}\n')
        return 0
    planned = dict(commands)
    loaded = _node_value(planned, CONTROLLER_NODE, 'checkpoint')
    if _node_value(planned, CONTROLLER_NODE, 'control_law') == LEARNED_LAW and not loaded:
        _say('WARNING: ddpg_nnftsmc runs WITHOUT a compensator checkpoint: the learned '
             'compensation a = 0 (the weakest law; pass --checkpoint PATH)')
    elif loaded:
        _say(f'controller checkpoint: {describe_checkpoint(loaded)}')
    _announce(planned)
    stop = threading.Event()
    received = []

    def on_signal(signum, _frame):
        received.append(signum)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    group = ProcessGroup(log_dir=args.log_dir, sigint_timeout=args.sigint_timeout,
                         sigterm_timeout=args.sigterm_timeout)
    code = 0
    reporter = first = None
    try:
        if not args.no_report:
            # First: tick 0 waits for its subscription (start gate).
            scenario = load_scenario(args.scenario)
            gate = _node_value(planned, ARM_SIM_NODE, 'start_requires_subscribers') or ''
            # arm_sim's start waits for the monitor's ~/done (it follows ~/state then)
            state = f'{DONE_TOPIC}@{MONITOR_NODE}' in gate
            reporter = EpisodeReporter(args.loop, args.episodes, stop, scenario.steps,
                                       scenario.dt, state)
        for node, command in commands:
            if stop.is_set():
                break
            # The nodes' own PYTHONPATH; the caller's ROS_DOMAIN_ID (bringup is not isolated).
            env = ros_environment(node_command(node).env, isolate=False)
            child = group.start(node, command, env=env, inherit_env=False)
            _say(f'started {node} (pid {child.pid})')
        _say('running; Ctrl-C to stop every node')
        first = None
        while not stop.is_set():
            first = group.wait_any(timeout=0.5, stop_event=stop)
            if first is not None:
                break
            if reporter is not None:
                reporter.poll()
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
        elif received:
            _say(f'{signal.Signals(received[0]).name}: stopping all nodes')
        else:
            _say('stopping all nodes')
    finally:
        # A second Ctrl-C while stopping must not abandon the children.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        started = time.monotonic()
        if reporter is not None:
            reporter.close()
        codes = group.stop_all()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    summary = ', '.join(f'{n}: {describe_returncode(c)}' for n, c in codes.items())
    _say(f'all nodes stopped in {time.monotonic() - started:.1f} s ({summary})')
    return 130 if received and first is None else code  # Ctrl-C: 130, as every verb


def _announce(commands: Dict[str, List[str]]):
    """Say where the trainer saves its actors and where Foxglove connects (made dirs)."""
    saved = _node_value(commands, TRAINER_NODE, 'checkpoint_out')
    if saved:
        os.makedirs(os.path.dirname(saved) or '.', exist_ok=True)
        _say(f'the trainer saves the actors it publishes to {saved} (at every publication '
             f'and at Ctrl-C); run them with: nnftsmc bringup --checkpoint {saved}')
    bag = _node_value(commands, RECORDER_NODE, 'output')
    if bag:
        os.makedirs(os.path.dirname(bag) or '.', exist_ok=True)
        _say(f'recording to {bag}')
    if FOXGLOVE_NODE in commands:
        port = _command_value(commands[FOXGLOVE_NODE], 'port') or '8765'
        host = _command_value(commands[FOXGLOVE_NODE], 'host') or '127.0.0.1'
        from nnftsmc_ros.ros.foxglove_channels import layout_hint
        layout = layout_hint(_command_value(commands[FOXGLOVE_NODE], 'robot'))
        _say(f'Foxglove: Open connection > Foxglove WebSocket > ws://{host}:{port} '
             f'(subprotocol foxglove.sdk.v1), then import {layout}')


def _quote(text: str) -> str:
    if text and all(c.isalnum() or c in '/._-:=,+@%' for c in text):
        return text
    return "'" + text.replace("'", "'\\''") + "'"


def main(args: Optional[List[str]] = None) -> int:
    """Run ``bringup``; exit code 0 ok, 1 a node died or a file is missing, 2 bad usage, 130."""
    parsed = build_parser().parse_args(args)
    try:
        return run(parsed)
    except LaunchError as err:
        sys.stderr.write(f'bringup: error: {err}\n')
        return getattr(err, 'exit_code', 2)
    except OSError as err:
        sys.stderr.write(f'bringup: error: cannot start a node: {err}\n')
        return 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
