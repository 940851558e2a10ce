"""
The controller node under bad input: it never dies, never sends a non-finite torque.

In-process (private rclpy Context): huge, NaN, wrong-size and far-future states, bad
checkpoints at run time, a latched fault and ~/reset, all reported on /diagnostics.  Then the
installed executable at start-up: a bad checkpoint or parameter is one line and exit 1.
"""

import math
import subprocess

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.learning.compensator import default_checkpoint_path
from nnftsmc_ros.nodes.controller import Controller
import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_graph_test_utils import Probe
from std_srvs.srv import Trigger
from test_control_step import write_bad_checkpoints

pytestmark = pytest.mark.processes

Q, DQ = (0.1, -0.05), (0.2, 0.4)


def start(ros, **params):
    overrides = [Parameter(k.replace('__', '.'), value=v) for k, v in params.items()]
    ctl = ros.add(Controller(context=ros.context, parameter_overrides=overrides))
    probe = ros.add(Probe(ros.context))
    probe.diagnostics = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', probe.diagnostics.append, 10)
    assert ros.spin_until(lambda: ctl.state_sub.get_publisher_count() >= 1
                          and ctl.command_pub.get_subscription_count() >= 1
                          and ctl.diag_pub.get_subscription_count() >= 1)
    return ctl, probe


def answered(ros, probe, n):
    assert ros.spin_until(lambda: len(probe.commands) >= n), (n, len(probe.commands))
    assert all(math.isfinite(v) for cmd in probe.commands for v in cmd)


def last_status(probe):
    status = probe.diagnostics[-1].status[0]
    return status.level, status.message, {kv.key: kv.value for kv in status.values}


@pytest.mark.parametrize('law', LAW_NAMES)
def test_bad_states_never_kill_it(ros, law):
    ctl, probe = start(ros, control_law=law, warn_period=10.0, diagnostics_period=0.05)
    probe.state(0, Q, DQ)
    answered(ros, probe, 1)
    bad = [(1, (1e140, 1e140), (1e200, 1e200), 'rejected_out_of_bounds'),
           (1, (0.0, 0.0), (-1e200, 1e200), 'rejected_out_of_bounds'),
           (1, (math.nan, 0.0), DQ, 'rejected_nonfinite'),
           (1, (0.0,), DQ, 'rejected_size'),
           (2 * 10**12, Q, DQ, 'rejected_tick'),   # stamp 2e9 s
           (100_000, Q, DQ, 'rejected_tick')]      # stamp 100 s
    for k, q, dq, counter in bad:
        before = ctl.counters[counter]
        probe.state(k, q, dq)
        assert ros.spin_until(lambda: ctl.counters[counter] == before + 1), counter
    for k in (1, 2):  # not stale: the run goes on
        probe.state(k, Q, DQ)
        answered(ros, probe, k + 1)
    assert ctl.counters['rejected_stale'] == 0 and ctl.core.record.n == 3
    n = len(probe.diagnostics)
    assert ros.spin_until(lambda: len(probe.diagnostics) > n + 1)
    level, _, values = last_status(probe)
    assert level == DiagnosticStatus.OK
    assert values['rejected_out_of_bounds'] == '2' and values['rejected_tick'] == '2'
    assert values['rejected_nonfinite'] == '1' and values['states_rejected'] == '6'
    assert values['law'] == law and values['fault'] == 'none'
    assert float(values['compute_us_p99']) >= float(values['compute_us_p50']) > 0.0


def test_bad_checkpoints_refused_fault_and_reset(ros, tmp_path):
    ckpt = default_checkpoint_path()
    if ckpt is None:
        pytest.skip('no shipped checkpoint')
    ctl, probe = start(ros, control_law='ddpg_nnftsmc', checkpoint=ckpt, warn_period=10.0,
                       diagnostics_period=0.05)
    running = ctl.core.compensator
    for name, path in write_bad_checkpoints(str(tmp_path)).items():
        result = ctl.set_parameters([Parameter('checkpoint', value=path)])[0]
        assert not result.successful and 'refused' in result.reason, name
        assert ctl.core.compensator is running and ctl.core._pending is None
    for name, value in (('fault_torque', math.nan), ('max_state_age', math.inf),
                        ('nnftsmc.kd', 1e6), ('rbf_smc.nodes', 10**6)):
        result = ctl.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name.split('.')[-1] in result.reason
    probe.state(0, Q, DQ)
    answered(ros, probe, 1)
    assert probe.commands[0] != [0.0, 0.0]
    # A fault: |tau| above fault_torque -> zero torque, ERROR on /diagnostics, until ~/reset.
    assert ctl.set_parameters([Parameter('fault_torque', value=1e-3)])[0].successful
    for k in (1, 2, 0):
        probe.state(k, Q, DQ)
        answered(ros, probe, len(probe.commands) + 1)
        assert probe.commands[-1] == [0.0, 0.0]
    assert ros.spin_until(lambda: last_status(probe)[0] == DiagnosticStatus.ERROR
                          and last_status(probe)[2]['fault_ticks'] == '2')
    level, message, values = last_status(probe)
    assert 'torque_out_of_bounds' in message and values['faults'] == '1'
    assert ctl.set_parameters([Parameter('fault_torque', value=1e4)])[0].successful
    client = probe.create_client(Trigger, '/controller/reset')
    assert client.wait_for_service(timeout_sec=2.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done) and future.result().success
    probe.state(0, Q, DQ)
    answered(ros, probe, 5)
    assert probe.commands[-1] == probe.commands[0]
    assert ros.spin_until(lambda: last_status(probe)[2]['fault'] == 'none')


def test_bad_parameters_at_start_are_one_line(ros):
    """In-process: what exits 1 with one line at start (run_main logs the ValueError)."""
    cases = [('max_state_age', math.nan, 'max_state_age must be finite'),
             ('fault_torque', 'abc', 'parameter fault_torque'),
             ('qos_depth', 0, 'qos_depth must be in'),
             ('nnftsmc.kd', 1e6, 'nnftsmc.kd = 1e.06 is outside'),
             ('rbf_smc.nodes', 10**6, 'rbf_smc.nodes'),
             ('checkpoint', '/nonexistent.npz', 'cannot read checkpoint')]
    for name, value, text in cases:
        with pytest.raises(ValueError, match=text) as info:
            Controller(context=ros.context, parameter_overrides=[Parameter(name, value=value)])
        assert '\n' not in str(info.value)


def run_controllers(arg_lists, timeout=60.0):
    """Start one controller per argument list at once; return [(exit code, output)]."""
    argv, env = node_command('controller')
    procs = []
    try:
        for args in arg_lists:
            procs.append(subprocess.Popen(argv + ['--ros-args'] + args,
                                          env=ros_environment(env), stdout=subprocess.PIPE,
                                          stderr=subprocess.STDOUT))
        return [_finish(p, timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def _finish(proc, timeout):
    out = proc.communicate(timeout=timeout)[0].decode(errors='replace')
    return proc.returncode, out


def test_bad_start_is_one_line_and_exit_1(tmp_path):
    paths = write_bad_checkpoints(str(tmp_path))
    cases = [(['-p', f'checkpoint:={paths["truncated"]}'], 'BadZipFile'),
             (['-p', f'checkpoint:={paths["npy"]}'], 'not an .npz archive'),
             (['-p', f'checkpoint:={paths["empty"]}', '-p', 'max_state_age:=.nan'],
              'max_state_age must be finite')]
    for (args, text), (code, out) in zip(cases, run_controllers([c[0] for c in cases])):
        lines = [line for line in out.splitlines() if line.strip()]
        assert code == 1, (args, out)
        assert len(lines) == 1 and 'cannot start' in lines[0] and text in lines[0], out
        assert 'Traceback' not in out


def test_fault_in_lockstep_completes_the_run(tmp_path):
    """A fault mid-run (fault_torque 60 N m): zero torque from then on, the run still ends."""
    from nnftsmc_ros.harness.ros_runner import run_ros_episode
    from ros_graph_test_utils import write_scenario
    path = write_scenario(tmp_path / 'short.yaml', 0.3,
                          initial_state={'position': [0.0, 0.0], 'velocity': [1.0, 1.0]})
    ep = run_ros_episode(path, 'nnftsmc', extra_controller_params={'fault_torque': 60.0},
                         timeout=60.0, workdir=str(tmp_path / 'run'))
    counters = ep.extra['controller_counters']
    assert len(ep.t) == 300 and counters['faults'] == 1
    assert counters['torque_out_of_bounds'] == 1 and counters['fault_ticks'] > 0
    tau = ep.extra['controller_tau']
    # Headless, |tau| first exceeds 60 N m at tick 35 on this scenario (tau = 0 at tick 0).
    assert np.all(tau[35:] == 0.0) and np.all(np.abs(tau[:35]) <= 60.0)
    assert np.all(np.abs(tau[1:35]).max(axis=1) > 0.0)
    assert np.all(np.isfinite(ep.q)) and np.all(np.isfinite(tau))
