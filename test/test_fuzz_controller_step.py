"""
Property-based fuzzing (hypothesis) of the controller's tick: any JointState content in.

Whatever the names, positions, velocities and stamp (tick) of a sequence of states, the pure
state check + law step of :class:`nnftsmc_ros.control.step.ControllerStep` raises nothing,
answers only with a finite torque inside ``fault_torque`` (or the documented zero torque
of a latched fault), and counts every state it does not answer under one ``rejected_*``
counter.
"""

import math

from hypothesis import assume, given, HealthCheck, settings, strategies as st
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, GAIN_BOUNDS, LAW_NAMES
from nnftsmc_ros.control.controllers import validate_gains
from nnftsmc_ros.control.state_check import MAX_POSITION, MAX_VELOCITY
from nnftsmc_ros.control.step import (COMMAND, ControllerStep, REJECTED, REPEATED, SAFE,
                                      SAFE_TORQUE)
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_compensator
import pytest

pytestmark = pytest.mark.unit

SCENARIO = load_scenario()
JOINTS = ['joint1', 'joint2']
FUZZ = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-2.0, max_value=2.0),
    st.sampled_from([0.0, -0.0, 1e140, -1e200, 1e308, 5e-324, MAX_POSITION, MAX_VELOCITY,
                     -MAX_VELOCITY * 1.0000001, math.pi]))
names = st.one_of(st.just(JOINTS), st.just(JOINTS[::-1]),
                  st.lists(st.sampled_from(JOINTS + ['joint3', '', 'shoulder']), max_size=3),
                  st.lists(st.text(max_size=6), max_size=3))
ticks = st.one_of(st.integers(0, 30), st.integers(-2**31 * 10**3, 2**31 * 10**3),
                  st.sampled_from([0, 11_000, 11_001, 100_000, 2 * 10**12]))
states = st.tuples(names, st.lists(numbers, max_size=3), st.lists(numbers, max_size=3),
                   ticks)


def _compensator():
    path = default_checkpoint_path()
    return load_compensator(path) if path else None


COMPENSATOR = _compensator()


def check_answers(step, sequence):
    """Feed the states; assert the documented outcome of each."""
    for name_list, position, velocity, k in sequence:
        before = dict(step.counters)
        ans = step.step(name_list, position, velocity, k, k * 1_000_000, 0)
        assert ans.kind in (COMMAND, REPEATED, SAFE, REJECTED)
        if ans.kind == REJECTED:
            grown = [key for key, v in step.counters.items() if v != before[key]]
            assert sorted(grown) == sorted(['states', ans.reason.counter])
            assert ans.reason.counter.startswith('rejected_') and ans.tau is None
            continue
        tau1, tau2 = ans.tau
        assert math.isfinite(tau1) and math.isfinite(tau2)
        assert abs(tau1) <= step.fault_torque and abs(tau2) <= step.fault_torque
        if ans.kind == SAFE:
            assert ans.tau == SAFE_TORQUE and step.fault is not None


@FUZZ
@given(law=st.sampled_from(LAW_NAMES), sequence=st.lists(states, min_size=1, max_size=8))
def test_any_joint_state_content(law, sequence):
    gains = {name: validate_gains(name) for name in DEFAULT_GAINS}
    step = ControllerStep(SCENARIO, law, gains, COMPENSATOR if law == 'ddpg_nnftsmc' else None)
    check_answers(step, sequence)


def gains_inside_bounds(law):
    """Strategy: one gain of ``law`` anywhere inside its admissible and measured bounds."""
    keys = [k for k in DEFAULT_GAINS[law] if k != 'nodes']

    def value(key, default):
        lo, hi = GAIN_BOUNDS.get(law, {}).get(key, (None, None))
        lo = lo if lo is not None else default * 0.5
        hi = hi if hi is not None else max(default * 2.0, 1.0)
        return st.floats(min_value=lo, max_value=hi)

    def one(key):
        default = DEFAULT_GAINS[law][key]
        if isinstance(default, (list, tuple)):  # one value per joint (tde_nnftsmc.kv, a_max)
            return st.tuples(*(value(key, d) for d in default)).map(
                lambda v: {key: list(v)})
        return value(key, default).map(lambda v: {key: v})
    return st.sampled_from(keys).flatmap(one)


physical = st.floats(min_value=-MAX_VELOCITY, max_value=MAX_VELOCITY)
inside = st.tuples(st.just(JOINTS), st.lists(st.floats(-MAX_POSITION, MAX_POSITION),
                                             min_size=2, max_size=2),
                   st.lists(physical, min_size=2, max_size=2), st.integers(0, 50))


@FUZZ
@given(data=st.data(), law=st.sampled_from(LAW_NAMES))
def test_gains_and_states_inside_the_bounds(data, law):
    """Every admissible gain and physical state: finite torque or a latched fault, no raise."""
    try:
        change = data.draw(gains_inside_bounds(law))
        law_gains = validate_gains(law, change)
    except ValueError:  # e.g. an exclusive bound hit exactly, or a sum bound
        assume(False)
    gains = {name: validate_gains(name) for name in DEFAULT_GAINS}
    gains[law] = law_gains
    step = ControllerStep(SCENARIO, law, gains, COMPENSATOR if law == 'ddpg_nnftsmc' else None)
    check_answers(step, data.draw(st.lists(inside, min_size=1, max_size=6)))
