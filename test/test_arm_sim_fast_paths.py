"""
arm_sim's per-tick shortcuts on a URDF arm equal what they replace (doc/n_joints_ros.md).

The clamp without numpy equals ``RobotPlant.clamp_joints``; the state kept from the step
equals the plant's; a record row holds t_k, the state and the applied torque; a plant
changed by a fault is read again.
"""

from dataclasses import replace
import math
import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.sim_loop import ArmSimCore, PUBLISH
from nnftsmc_ros.control.step import applied_torque
import numpy as np
import pytest

pytestmark = pytest.mark.unit

PANDA = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                     'scenarios', 'panda_default.yaml')


@pytest.fixture(scope='module')
def core():
    """Return a Panda lockstep core, started, with state 0 published."""
    core = ArmSimCore(replace(load_scenario(PANDA), duration=0.05), 'lockstep')
    assert core.start(0.0) == PUBLISH
    core.published(0.0)
    return core


def test_clamp_equals_the_plants(core):
    """Per joint min(max(tau, -limit), limit) = clamp_joints, bit for bit, also at the limit."""
    rng = np.random.default_rng(7)
    limit = np.array(core.plant.torque_limit)
    cases = [rng.uniform(-3.0, 3.0, core.n) * limit for _ in range(200)]
    cases += [limit.copy(), -limit, np.zeros(core.n), -np.zeros(core.n)]
    for tau in cases:
        values = tuple(tau.tolist())
        assert core._clamp(values) == tuple(core.plant.clamp_joints(values)[0].tolist())


def test_state_kept_from_the_step_and_the_record_row(core):
    """state() after a step is the plant's state; row k = (t_k, x_k, applied torque)."""
    for i in range(5):
        k, x = core.k, core.plant.x
        tau = [float(v) for v in np.linspace(-200.0, 200.0, core.n) * (i + 1)]
        assert core.command(tau, 0.001 * (i + 1)) == PUBLISH
        core.published(0.001 * (i + 1))
        q, dq, effort = core.state()
        assert q + dq == core.plant.x and effort == core.applied
        assert core.record.rows[k].tolist() == [k * core.dt, *x, *core.applied]
        assert core.record.times[k + 1, 0] == 0.001 * (i + 1)
    core.published(1.0)  # a republish keeps the first publication time
    assert core.record.times[core.k, 0] == 0.001 * 5


def test_a_fault_reads_the_held_plant_again(core):
    """A step that diverges holds the arm: state() is the held plant state, velocity 0."""
    core.plant.step_joints = lambda tau: (_ for _ in ()).throw(ValueError('diverged'))
    try:
        before = core.plant.x
        assert core.command([0.0] * core.n, 0.01) == PUBLISH
        q, dq, _ = core.state()
        assert q == before[:core.n] and dq == (0.0,) * core.n and q + dq == core.plant.x
        assert core.counters['faults'] == 1
    finally:
        del core.plant.step_joints


def test_applied_torque_refuses_what_is_not_finite_or_too_large():
    """The effort echo: n finite values within MAX_TORQUE, else None (the law ignores it)."""
    names = ('a', 'b')
    assert applied_torque(names, [1.0, -2.0], names) == (1.0, -2.0)
    assert applied_torque(('b', 'a'), [1.0, -2.0], names) == (-2.0, 1.0)
    for bad in ([math.nan, 0.0], [0.0, math.inf], [2e5, 0.0], [1.0], ['x', 0.0]):
        assert applied_torque(names, bad, names) is None
