"""Unit tests of arm_sim's loop on URDF arms (issue 22): n joints, names, limits, lockstep."""

from dataclasses import replace
import os

from nnftsmc_ros.arm.limits import DEFAULT_TORQUE_LIMIT
from nnftsmc_ros.arm.robot_plant import plant_and_model
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.sim_loop import ArmSimCore, FINISHED, PUBLISH
from nnftsmc_ros.arm.sim_params import ParameterError
from nnftsmc_ros.control.simulate import build_law, run_episode
import numpy as np
import pytest

pytestmark = pytest.mark.unit

SCENARIOS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                         'scenarios')


def robot_scenario(name, duration):
    """Return a packaged scenario (``panda_default``, ``ur5_default``) with another duration."""
    return replace(load_scenario(os.path.join(SCENARIOS, name + '.yaml')), duration=duration)


def started(sc, **kw):
    core = ArmSimCore(sc, 'lockstep', **kw)
    assert core.start(0.0) == PUBLISH
    core.published(0.0)
    return core


@pytest.mark.parametrize('name', ['panda_default', 'ur5_default'])
def test_urdf_arm_joints_limits_and_command_length(name):
    """States carry the model's n joints; a command of another length is rejected, counted."""
    sc = robot_scenario(name, 0.01)
    plant, model = plant_and_model(sc)
    core = started(sc)
    assert core.n == model.n == len(core.joint_names) and core.n in (6, 7)
    assert core.joint_names == tuple(model.joint_names)
    assert np.array_equal(core.plant.torque_limit, np.array(sc.torque_limit))
    q, dq, tau = core.state()
    assert len(q) == len(dq) == len(tau) == core.n
    assert np.allclose(q, sc.position) and tau == (0.0,) * core.n
    assert core.command([0.0, 0.0], 0.001) is None
    assert core.counters['rejected_length'] == 1 and core.k == 0
    assert any('expected %d' % core.n in text for _, text, _ in core.take_events())
    big = [1e4] * core.n
    assert core.command(big, 0.002) == PUBLISH
    assert core.counters['clamped'] == 1 and core.k == 1
    assert np.array_equal(core.applied, np.array(sc.torque_limit))
    assert core.record.rows.shape[1] == 1 + 3 * core.n


def test_urdf_arm_per_joint_parameters_checked_against_n():
    """torque_limit and watchdog_torque: one per joint or refused with the joint names."""
    sc = robot_scenario('panda_default', 0.01)
    core = started(sc, torque_limit=5.0, watchdog_torque=[0.0, 0.0])
    assert core.plant.torque_limit.tolist() == [5.0] * 7 and core.safe_torque == (0.0,) * 7
    core.set_safe_torque([9.0] + [0.0] * 6)
    assert core.safe_torque == (5.0,) + (0.0,) * 6  # clamped to the limit
    with pytest.raises(ParameterError, match=r'torque_limit: expected a number or a list of 7'):
        core.check_parameter('torque_limit', (1.0, 2.0))
    with pytest.raises(ParameterError, match=r'watchdog_torque: expected 7 numbers.*panda'):
        core.check_parameter('watchdog_torque', (1.0, 2.0))


def test_paper_arm_per_joint_parameters_still_two():
    """The paper arm: the default limit, and 2 numbers per joint parameter."""
    core = started(replace(load_scenario(), duration=0.01))
    assert core.n == 2 and core.plant.torque_limit == DEFAULT_TORQUE_LIMIT
    with pytest.raises(ParameterError, match='torque_limit: expected a number or a list of 2'):
        core.set_torque_limit([1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match='watchdog_torque: expected 2 numbers'):
        core.set_safe_torque([1.0])


def test_panda_lockstep_equals_headless_bit_for_bit():
    """Panda answered by nnftsmc tick by tick (effort handed back) is the headless run."""
    sc = robot_scenario('panda_default', 0.1)
    ref = run_episode(sc, build_law(sc, 'nnftsmc'))
    law = build_law(sc, 'nnftsmc')
    law.reset()
    core = started(sc)
    now = 0.0
    while not core.done:
        t = core.k * sc.dt
        q, dq, _ = core.state()
        qd, dqd, ddqd = sc.reference.sample(t)
        tau = law.compute(t, q, dq, qd, dqd, ddqd)
        now += 1e-4
        assert core.command(list(tau), now) == (FINISHED if core.done else PUBLISH)
        core.published(now)
    rows, n = core.record.rows[:core.k], core.n
    assert core.k == sc.steps == len(ref.t)
    assert np.array_equal(rows[:, 1:1 + n], ref.q)
    assert np.array_equal(rows[:, 1 + n:1 + 2 * n], ref.dq)
    assert np.array_equal(rows[:, 1 + 2 * n:], ref.tau)


@pytest.mark.parametrize('name', ['panda_default', 'ur5_default'])
def test_controller_step_on_urdf_arm(name):
    """ControllerStep: the model's joints, the arm's law, n torques, 4 + 4 n state, record."""
    from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
    from nnftsmc_ros.control.step import COMMAND, ControllerStep, SAFE, state_layout
    sc = robot_scenario(name, 0.01)
    _, model = plant_and_model(sc)
    gains = {law: validate_gains(law) for law in DEFAULT_GAINS}  # the node's defaults
    step = ControllerStep(sc, 'nnftsmc', gains)
    n = model.n
    assert step.joint_names == tuple(model.joint_names) and step.n == n
    names = list(model.joint_names)
    ans = step.step(names, list(sc.position), list(sc.velocity), 0)
    assert ans.kind == COMMAND and len(ans.tau) == n
    ref = build_law(sc, 'nnftsmc')
    ref.reset()
    qd, dqd, ddqd = sc.reference.sample(0.0)
    assert ans.tau == tuple(ref.compute(0.0, sc.position, sc.velocity, qd, dqd, ddqd))
    d = [0.0] * len(step.layout)
    step.fill_state(d)
    assert step.layout == state_layout(n) and len(d) == 4 + 4 * n
    e1 = dict(zip(step.layout, d))
    assert [e1[f'e1_{j + 1}'] for j in range(n)] == [q - r for q, r in zip(sc.position, qd)]
    assert step.record.rows().shape == (1, 4 * n + 2)
    assert step.step(names[:2], [0.0, 0.0], [0.0, 0.0], 1).kind == 'rejected'
    step.fault_torque = 1e-9
    assert step.step(names, list(sc.position), list(sc.velocity), 1).tau == (0.0,) * n
    assert step.fault is not None and step.step(names, list(sc.position), list(sc.velocity),
                                                2).kind == SAFE


def test_monitor_errors_of_seven_joints():
    """Read episode errors (bringup's) from the 4 + 4 n layout: E_s, E_v, |a| of every joint."""
    from nnftsmc_ros.control.step import state_layout
    from nnftsmc_ros.harness.monitor import EpisodeErrors, format_summary
    layout = state_layout(7)
    errors = EpisodeErrors(3)
    for k in range(3):
        row = dict.fromkeys(layout, 0.0)
        row['k'] = float(k)
        row['e1_7'], row['e2_3'], row['a5'] = 0.5, -2.0, 1.0
        errors.add([row[name] for name in layout])
    s = errors.summary()
    assert s['ticks'] == 3 and len(s['rms_position']) == 7
    assert s['rms_position'] == [0.0] * 6 + [0.5] and s['rms_velocity'][2] == 2.0
    assert s['mean_abs_a'][4] == 1.0 and sum(s['mean_abs_a']) == 1.0
    assert 'joint 1 / 2 / 3 / 4 / 5 / 6 / 7' in format_summary(s)
