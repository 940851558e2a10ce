"""
The composed graph: arm_sim, controller (and the recorder) as nodes of one process.

Each test stops every process it started, also when it fails (``run_ros_episode`` does; the
SIGINT test in its ``finally``).
"""

import collections
import signal
import subprocess
import sys
import time

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.bags import BagReader
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens as stop_processes
from nnftsmc_ros.harness.ros_runner import run_ros_episode
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from ros_graph_test_utils import Probe, Ros, write_scenario
from std_msgs.msg import Bool

pytestmark = pytest.mark.processes


@pytest.mark.parametrize('composed', [True, ['--no-intra-process']],
                         ids=['intra-process', 'over-dds'])
def test_composed_lockstep_csv_equals_headless(tmp_path, composed):
    """Composed lockstep writes the headless CSV byte for byte (max abs difference 0)."""
    path = write_scenario(tmp_path / 'short.yaml', 0.3,
                          initial_state={'position': [0.2, -0.1], 'velocity': [0.0, 0.1]})
    ep = run_ros_episode(path, 'nnftsmc', timeout=60.0, workdir=str(tmp_path / 'run'),
                         composed=composed)
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, 'nnftsmc'))
    assert len(ep.t) == len(ref.t) == 300
    for name in ('t', 'q', 'dq', 'tau', 'qd', 'dqd', 's'):
        assert np.max(np.abs(getattr(ep, name) - getattr(ref, name))) == 0.0, name
    ep.write_csv(str(tmp_path / 'composed.csv'))
    ref.write_csv(str(tmp_path / 'headless.csv'))
    assert (tmp_path / 'composed.csv').read_bytes() == (tmp_path / 'headless.csv').read_bytes()
    sim, ctl = ep.extra['sim_counters'], ep.extra['controller_counters']
    assert sim['commands'] == 300 and sim['republished'] == 0, sim
    assert ctl['repeated'] == 0 and ctl['episodes'] == 1, ctl
    log = (tmp_path / 'run' / 'composed.log').read_text()
    expected = 'DDS delivery' if composed is not True else 'intra-process delivery'
    assert 'running controller, arm_sim in one process' in log and expected in log, log


def test_composed_bag_holds_every_tick(tmp_path):
    """The in-process recorder gets every loop message from tick 0 and the latched done."""
    path = write_scenario(tmp_path / 'short.yaml', 0.3)
    bag = tmp_path / 'bag'
    ep = run_ros_episode(path, 'nnftsmc', timeout=60.0, workdir=str(tmp_path / 'run'),
                         bag_output=str(bag), composed=True)
    assert len(ep.t) == 300
    counts = collections.Counter()
    done = []
    reader = BagReader(str(bag))
    for message in reader.messages():
        counts[message.topic] += 1
        if message.topic == '/arm_sim/done':
            done.append(deserialize_message(message.data, Bool).data)
    for topic in ('/joint_states', '/effort_controller/commands', '/reference',
                  '/controller/state', '/clock'):
        assert counts[topic] == 301, (topic, counts)  # states 0..300, each answered
    assert done == [False, True], counts  # False at start (latched, replayed), True at the end


#: Hz: how often the composed process's executor wakes up by itself (arm_sim's 20 Hz
#: housekeeping timer, the 0.1 s spin_once timeout, the 1 Hz diagnostics of both nodes).
OWN_WAKEUPS_HZ = 20 + 10 + 2


def test_composed_realtime_loop_thread_is_answered(tmp_path):
    """
    arm_sim's loop thread in the composed process: its states reach the controller.

    Without a wake-up of the spin thread a state from the loop thread would wait for the
    executor's own next event, so the controller (state depth 1) could take at most one
    state per such wake-up.  It must take more than 4x that over the run's wall time, and
    answer them.  The share of periods answered in time is a speed, measured by
    ``nnftsmc ros-benchmark`` (the README's "1 kHz real time" row), not asserted here.
    """
    path = write_scenario(tmp_path / 'short.yaml', 0.5)
    ep = run_ros_episode(path, 'nnftsmc', timeout=60.0, workdir=str(tmp_path / 'run'),
                         extra_sim_params={'mode': 'realtime'}, composed=True)
    sim, ctl = ep.extra['sim_counters'], ep.extra['controller_counters']
    assert len(ep.t) == 500 and np.isfinite(ep.q).all()
    without_wakeup = OWN_WAKEUPS_HZ * ep.wall_s
    facts = (sim, ctl, ep.wall_s)
    assert ctl['states'] > 4 * without_wakeup, facts
    assert ctl['states'] <= sim['states'] and ctl['commands'] <= ctl['states'], facts
    assert sim['commands'] > 4 * without_wakeup, facts  # the answers reach arm_sim
    assert ctl['rejected_nonfinite'] == 0, facts


def _start_composed(args, log):
    argv, env = node_command('composed')
    return subprocess.Popen(argv + list(args), env=ros_environment(env), stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_composed_parameters_topics_and_sigint(tmp_path, mode):
    """Node-prefixed -p reach one node; another process sees the topics; SIGINT exits 0."""
    path = write_scenario(tmp_path / 'long.yaml', 30.0)
    harness = Ros()
    procs = []
    log_path = tmp_path / 'composed.log'
    log = open(log_path, 'wb')
    try:
        # Still importing (rclpy, numpy, the nodes): a Ctrl-C then ends it with 0 too.  As
        # ``python -m``: the console script's own wrapper imports importlib.metadata first,
        # where a SIGINT is a KeyboardInterrupt before any code of the package runs.
        early = subprocess.Popen(
            [sys.executable, '-m', 'nnftsmc_ros.nodes.composed', '--ros-args', '-p',
             f'arm_sim:mode:={mode}'], env=ros_environment(node_command('composed')[1]),
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(early)
        time.sleep(0.5)
        early.send_signal(signal.SIGINT)
        assert early.wait(timeout=30.0) == 0, log_path.read_text()
        probe = harness.add(Probe(harness.context))
        proc = _start_composed(['--ros-args', '-p', f'scenario_file:={path}',
                                '-p', f'arm_sim:mode:={mode}',
                                '-p', 'arm_sim:realtime_loop:=timer',
                                '-p', 'controller:control_law:=tsmc'], log)
        procs.append(proc)
        # The loop runs (lockstep: as fast as it goes) and a process outside sees it, also
        # the topics no node of the process reads (built only for such a reader).
        assert harness.spin_until(lambda: len(probe.states) >= 50 and probe.commands
                                  and probe.references and probe.diag, 40.0), \
            log_path.read_text()
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15.0) == 0, log_path.read_text()
    finally:
        stop_processes(procs, grace=2.0)
        log.close()
        harness.close()
    text = log_path.read_text()
    assert 'Traceback' not in text, text
    assert f'mode {mode}' in text and 'law tsmc' in text, text
    assert 'composed: stopped in' in text and 'arm_sim stopping at tick' in text, text
    ticks = [p.header.stamp for p in probe.states]
    assert ticks[-1].sec * 10**9 + ticks[-1].nanosec > 0  # the run went on past tick 0


def test_bringup_composed_plan():
    """The plan of bringup --composed: one process for the loop nodes, params per node."""
    from nnftsmc_ros.tools.bringup import build_parser, plan
    args = build_parser().parse_args(['--composed', '--record', '--mode', 'realtime',
                                      '--law', 'tsmc', '--param',
                                      'arm_sim:realtime_loop:=timer'])
    commands = dict(plan(args))
    assert list(commands) == ['composed']  # no trainer: nothing feeds it without learn_online
    command = commands['composed']
    assert '--record' in command
    ros_args = command[command.index('--ros-args'):]
    assert ros_args.count('--params-file') >= 2  # arm_sim.yaml, controller.yaml (+ recorder)
    for text in ('arm_sim:mode:=realtime', 'controller:control_law:=tsmc',
                 'arm_sim:realtime_loop:=timer', 'arm_sim:publisher_depth:=1000'):
        assert text in ros_args, (text, ros_args)
    assert not any(a.startswith(('mode:=', 'control_law:=')) for a in ros_args)
