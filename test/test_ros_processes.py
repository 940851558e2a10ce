"""
Multi-process tests: arm_sim and controller as the installed executables, over DDS.

Each test stops every process it started, also when it fails.
"""

import dataclasses
import os
import signal
import subprocess
import time

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens as stop_processes
from nnftsmc_ros.harness.ros_runner import run_ros_episode
import numpy as np
import pytest
from ros_graph_test_utils import Probe, Ros, write_scenario

pytestmark = pytest.mark.processes

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def _config(name):
    installed = os.path.join(ROOT, 'install', 'nnftsmc_ros', 'share', 'nnftsmc_ros', 'config',
                             name)
    return installed if os.path.isfile(installed) else os.path.join(ROOT, 'config', name)


def assert_equals_headless(ros_ep, ref, torque_limit):
    """
    Check a lockstep run against the headless one: every series within 1e-9, every tick.

    The controller's torque is what the plant applied, up to the torque limit (per joint).
    """
    assert len(ros_ep.t) == len(ref.t) == 500
    for name in ('t', 'q', 'dq', 'tau', 'qd', 'dqd', 's'):
        diff = np.max(np.abs(getattr(ros_ep, name) - getattr(ref, name)))
        assert diff <= 1e-9, (name, diff)
    limit = np.asarray(torque_limit)
    assert np.array_equal(np.clip(ros_ep.extra['controller_tau'], -limit, limit), ref.tau)
    # Every tick answered once: a state republished while the controller was still
    # discovering (0.1 s, a loaded machine) is answered twice, the copy dropped.
    sim = ros_ep.extra['sim_counters']
    assert sim['commands'] - sim['duplicates_dropped'] == 500, sim
    assert ros_ep.extra['ticks_per_second'] > 0.0


# ddpg_nnftsmc and tde_nnftsmc run the same check in their own tests below (with the
# shipped checkpoint; with arm_sim's torque limit below the controller's).
@pytest.mark.parametrize('law', ['nnftsmc', 'rbf_smc', 'tsmc', 'ntsmc'])
def test_lockstep_equals_headless(tmp_path, law):
    """Lockstep over DDS reproduces the headless time series (max abs difference <= 1e-9)."""
    path = write_scenario(tmp_path / 'short.yaml', 0.5,
                          initial_state={'position': [0.2, -0.1], 'velocity': [0.0, 0.1]})
    ros_ep = run_ros_episode(path, law, timeout=60.0, workdir=str(tmp_path / 'run'))
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, law))
    assert_equals_headless(ros_ep, ref, scenario.torque_limit)


def test_runner_gains_reach_the_controller(tmp_path):
    """Gains given to the runner are the controller's: the series equals that headless run."""
    path = write_scenario(tmp_path / 'short.yaml', 0.2)
    gains = {'kd': 90, 'Lambda': 1.0}
    ros_ep = run_ros_episode(path, 'nnftsmc', gains=gains, timeout=60.0)
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, 'nnftsmc', gains))
    default = run_episode(scenario, build_law(scenario, 'nnftsmc'))
    assert np.max(np.abs(ros_ep.tau - ref.tau)) <= 1e-9
    assert np.max(np.abs(ros_ep.tau - default.tau)) > 1e-3
    with pytest.raises(ValueError, match='eta'):
        run_ros_episode(path, 'nnftsmc', gains={'eta': 5.0})


def _start(node, args, log):
    argv, env = node_command(node)
    return subprocess.Popen(argv + ['--ros-args'] + args, env=ros_environment(env),
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def test_installed_executables_close_the_loop(tmp_path):
    """The shipped params files, two processes: states are answered, the run ends, Ctrl-C."""
    path = write_scenario(tmp_path / 'short.yaml', 0.3)
    procs = []
    harness = Ros()
    log = open(tmp_path / 'nodes.log', 'wb')
    try:
        probe = harness.add(Probe(harness.context))
        sim_rec, ctl_rec = str(tmp_path / 'sim.npz'), str(tmp_path / 'ctl.npz')
        procs.append(_start('controller', ['--params-file', _config('controller.yaml'),
                                           '-p', f'scenario_file:={path}',
                                           '-p', f'record_file:={ctl_rec}'], log))
        procs.append(_start('arm_sim', ['--params-file', _config('arm_sim.yaml'),
                                        '-p', f'scenario_file:={path}',
                                        '-p', f'record_file:={sim_rec}'], log))
        assert harness.spin_until(lambda: True in probe.done and os.path.exists(ctl_rec),
                                  30.0), (tmp_path / 'nodes.log').read_text()
        with np.load(sim_rec) as sim, np.load(ctl_rec) as ctl:
            rows, crow = sim['rows'], ctl['rows']
        assert rows.shape == (300, 7) and np.isfinite(rows).all()
        assert np.array_equal(rows[:, 5:7], crow[:300, 6:8])  # the controller's torque applied
        assert np.abs(rows[:, 5:7]).max() > 1.0
        assert all(p.poll() is None for p in procs)  # exit_on_done is false in the files
        # Ctrl-C to the controller, SIGTERM to arm_sim: both stop cleanly and soon.
        start = time.monotonic()
        procs[0].send_signal(signal.SIGINT)
        procs[1].send_signal(signal.SIGTERM)
        codes = [p.wait(timeout=10.0) for p in procs]
        assert time.monotonic() - start < 5.0
        assert codes[0] == 0, (tmp_path / 'nodes.log').read_text()
        assert codes[1] in (0, -signal.SIGTERM), (tmp_path / 'nodes.log').read_text()
    finally:
        stop_processes(procs)
        log.close()
        harness.close()


def _processes_mentioning(text):
    """Return the pids whose command line mentions ``text`` (read from /proc)."""
    pids = []
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/cmdline', 'rb') as f:
                    if text.encode() in f.read():
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


def test_runner_stops_everything_on_timeout_and_error(tmp_path):
    """A timeout or a node that fails to start raises; no started process is left."""
    path = write_scenario(tmp_path / 'long.yaml', 30.0)
    work = str(tmp_path / 'timeout_run')
    with pytest.raises(TimeoutError):
        run_ros_episode(path, 'nnftsmc', timeout=3.0, workdir=work)
    assert _processes_mentioning(work) == []
    work = str(tmp_path / 'error_run')
    with pytest.raises(RuntimeError, match='controller exited'):
        run_ros_episode(path, 'nnftsmc', extra_controller_params={'nnftsmc': {'eta': 5.0}},
                        timeout=30.0, workdir=work)
    assert _processes_mentioning(work) == []


def test_lockstep_equals_headless_with_compensator(tmp_path):
    """ddpg_nnftsmc with the shipped checkpoint: the node's compensator = the headless one."""
    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    from nnftsmc_ros.tools.benchmark import load_compensator
    ckpt = default_checkpoint_path()
    if ckpt is None:
        pytest.skip('no shipped checkpoint')
    path = write_scenario(tmp_path / 'short.yaml', 0.5)
    ros_ep = run_ros_episode(path, 'ddpg_nnftsmc', extra_controller_params={'checkpoint': ckpt},
                             timeout=60.0)
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, 'ddpg_nnftsmc',
                                          compensator=load_compensator(ckpt)))
    none = run_episode(scenario, build_law(scenario, 'ddpg_nnftsmc'))
    assert_equals_headless(ros_ep, ref, scenario.torque_limit)
    assert np.max(np.abs(ros_ep.tau - none.tau)) > 1e-3  # the compensator did act


def test_tde_uses_arm_sims_applied_torque_over_ros(tmp_path):
    """
    tde_nnftsmc over ROS estimates D from the state's effort (what arm_sim applied).

    arm_sim runs with its own ``torque_limit`` of 45 N m, below the scenario's [400, 200]
    that the controller knows: the commands are clamped for many ticks, and only the effort
    tells the controller so.  The run equals the headless loop on a plant with the 45 N m
    limit (where run_episode hands the law the clamped torque); a law that estimated from its
    own (400 / 200-clamped) output would follow another trajectory.
    """
    path = write_scenario(tmp_path / 'far.yaml', 0.5,
                          initial_state={'position': [1.0, 0.0], 'velocity': [0.0, 0.0]})
    ros_ep = run_ros_episode(path, 'tde_nnftsmc', timeout=60.0,
                             extra_sim_params={'torque_limit': 45.0},
                             workdir=str(tmp_path / 'run'))
    scenario = load_scenario(path)
    low = dataclasses.replace(scenario, torque_limit=(45.0, 45.0))
    ref = run_episode(low, build_law(scenario, 'tde_nnftsmc'))  # law told [400, 200]
    assert np.sum(np.abs(ros_ep.extra['controller_tau']) > 45.0) > 100  # clamped often
    assert_equals_headless(ros_ep, ref, low.torque_limit)
    # Without the applied torque (the law's own output, clamped to 400 / 200) it differs.
    law = build_law(scenario, 'tde_nnftsmc')
    law.set_applied = None  # run_episode then hands nothing in
    blind = run_episode(low, law)
    assert np.max(np.abs(blind.tau - ref.tau)) > 10.0 and np.max(np.abs(blind.q - ref.q)) > 1e-4
