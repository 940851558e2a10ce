"""Unit tests of the controller's pure core: state checks, timeline, tick, faults, record."""

import math
import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, LAW_NAMES, validate_gains
from nnftsmc_ros.control.record import EpisodeRecord
from nnftsmc_ros.control.simulate import build_law
from nnftsmc_ros.control.state_check import (check_age, check_joint_state, EPISODE,
                                             MAX_POSITION, max_tick, MAX_VELOCITY, NEXT,
                                             Rejected, REPEAT, RESYNC, Timeline)
from nnftsmc_ros.control.step import (COMMAND, ControllerStep, REJECTED, REPEATED, SAFE,
                                      SAFE_TORQUE, STATE_LAYOUT)
from nnftsmc_ros.learning.compensator import default_checkpoint_path
import numpy as np
import pytest

pytestmark = pytest.mark.unit

NAMES = ('joint1', 'joint2')
Q, DQ = (0.1, -0.05), (0.2, 0.4)


@pytest.fixture(scope='module')
def scenario():
    return load_scenario()


def all_gains():
    return {law: validate_gains(law) for law in DEFAULT_GAINS}


def make_step(scenario, law='nnftsmc', **kwargs):
    return ControllerStep(scenario, law, all_gains(), **kwargs)


def rejected(fn, *args):
    with pytest.raises(Rejected) as info:
        fn(*args)
    return info.value.counter


def test_check_joint_state_orders_and_rejects():
    assert check_joint_state(NAMES, Q, DQ) == (Q, DQ)
    assert check_joint_state(('joint2', 'joint1'), Q, DQ) == ((Q[1], Q[0]), (DQ[1], DQ[0]))
    assert rejected(check_joint_state, NAMES, (0.0,), DQ) == 'rejected_size'
    assert rejected(check_joint_state, NAMES + ('joint3',), (0.0,) * 3, (0.0,) * 3) == \
        'rejected_size'
    assert rejected(check_joint_state, ('a', 'b'), Q, DQ) == 'rejected_names'
    assert rejected(check_joint_state, (), Q, DQ) == 'rejected_names'
    assert rejected(check_joint_state, NAMES, (math.nan, 0.0), DQ) == 'rejected_nonfinite'
    assert rejected(check_joint_state, NAMES, Q, (0.0, -math.inf)) == 'rejected_nonfinite'
    # The state: finite but huge.
    assert rejected(check_joint_state, NAMES, (1e140, 0.0), (1e200, 0.0)) == \
        'rejected_out_of_bounds'
    assert rejected(check_joint_state, NAMES, Q, (0.0, MAX_VELOCITY * 1.01)) == \
        'rejected_out_of_bounds'
    edge = (MAX_POSITION, -MAX_POSITION), (MAX_VELOCITY, -MAX_VELOCITY)
    assert check_joint_state(NAMES, *edge) == edge  # the bounds themselves are inside


def test_check_age():
    check_age(0, 10**12, 0.0)  # 0: off
    check_age(990_000_000, 1_000_000_000, 0.011)
    with pytest.raises(Rejected, match='old'):
        check_age(900_000_000, 1_000_000_000, 0.01)


def test_timeline_bounds_and_decisions():
    tl = Timeline(max_tick(10_000), 1000)
    assert tl.last_tick == 11_000
    for k in (-1, 11_001, 2_000_000_000_000):  # a stamp of 2e9 s at dt = 1 ms
        with pytest.raises(Rejected) as info:
            tl.classify(k, True)
        assert info.value.counter == 'rejected_tick'
    assert tl.classify(5, False) == NEXT
    tl.accept(5)
    assert tl.classify(5, True) == REPEAT
    assert tl.classify(5, False) == NEXT  # not answered: computed again
    assert tl.classify(0, True) == EPISODE
    assert tl.classify(6, True) == NEXT and tl.classify(1005, True) == NEXT


def test_timeline_one_outlier_costs_at_most_one_state():
    # A far jump (within the run) is held back; the real next state is taken.
    tl = Timeline(max_tick(100_000), 1000)
    tl.accept(5)
    with pytest.raises(Rejected, match='ticks after'):
        tl.classify(90_000, True)
    assert tl.classify(6, True) == NEXT
    tl.accept(6)
    # A near outlier is answered; the next real state is stale, the one after resyncs.
    assert tl.classify(900, True) == NEXT
    tl.accept(900)
    with pytest.raises(Rejected) as info:
        tl.classify(7, True)
    assert info.value.counter == 'rejected_stale'
    assert tl.classify(8, True) == RESYNC
    tl.accept(8)
    assert tl.classify(9, True) == NEXT
    # Lockstep republishes the rejected state: the same tick twice also resyncs.
    tl.accept(500)
    with pytest.raises(Rejected):
        tl.classify(10, True)
    assert tl.classify(10, True) == RESYNC
    # A real jump (the controller stalled) is taken at the second state.
    tl.accept(10)
    with pytest.raises(Rejected):
        tl.classify(5000, True)
    assert tl.classify(5001, True) == RESYNC


def test_step_equals_the_core_law(scenario):
    for law in LAW_NAMES:
        step = make_step(scenario, law)
        ref = build_law(scenario, law)
        ref.reset()
        for k, (q, dq) in enumerate([(Q, DQ), ((0.11, -0.04), (0.19, 0.41))]):
            ans = step.step(NAMES, q, dq, k)
            t = k * scenario.dt
            assert ans.kind == COMMAND and ans.tau == ref.compute(t, q, dq,
                                                                  *scenario.reference.sample(t))
        d = [0.0] * len(STATE_LAYOUT)
        step.fill_state(d)
        v = dict(zip(STATE_LAYOUT, d))
        assert v['k'] == 1 and (v['s1'], v['s2']) == ref.s and v['compensator_version'] == -1
        assert step.record.n == 2 and step.record.rows()[1, 6] == ans.tau[0]


def test_step_republish_stale_and_episode(scenario):
    step = make_step(scenario, 'rbf_smc')
    first = step.step(NAMES, Q, DQ, 3)
    assert step.step(NAMES, Q, DQ, 3).kind == REPEATED
    assert step.step(NAMES, Q, DQ, 3).tau == first.tau
    assert step.step(NAMES, Q, DQ, 2).kind == REJECTED
    assert step.counters['rejected_stale'] == 1 and step.counters['repeated'] == 2
    assert np.abs(step.law.W).sum() > 0.0
    assert step.step(NAMES, Q, DQ, 0).kind == COMMAND  # tick 0: new episode, law reset
    assert step.counters['episodes'] == 1 and step.record.n == 1
    assert step.counters['commands'] == 4 and step.counters['ticks'] == 2


@pytest.mark.parametrize('law', LAW_NAMES)
def test_huge_and_bad_states_never_reach_the_law(scenario, law):
    step = make_step(scenario, law)
    bad = [((1e140, 1e140), (1e200, 1e200)), ((0.0, 0.0), (-1e200, 0.0)),
           ((math.nan, 0.0), DQ), ((1e308, -1e308), (1e308, 1e308))]
    for q, dq in bad:
        assert step.step(NAMES, q, dq, 1).kind == REJECTED
    assert step.step(NAMES, Q, DQ, 2_000_000_000_000).kind == REJECTED  # stamp 2e9 s
    assert step.step(NAMES, Q, DQ, 100_000).kind == REJECTED            # stamp 100 s
    assert step.counters['rejected_out_of_bounds'] == 3
    assert step.counters['rejected_tick'] == 2
    ans = step.step(NAMES, Q, DQ, 1)  # the run goes on
    assert ans.kind == COMMAND and all(math.isfinite(v) for v in ans.tau)
    assert len(step.record.rows()) == 2 and step.record.capacity == 11_001


def test_sig_overflow_is_a_fault_not_an_exception(scenario):
    """The laws themselves: a huge state gives +-inf or NaN, never OverflowError."""
    for law in LAW_NAMES:
        ctl = build_law(scenario, law)
        tau = ctl.compute(0.0, (1e140, 1e140), (1e200, 1e200), *scenario.reference.sample(0.0))
        assert not all(math.isfinite(v) and abs(v) < 1e300 for v in tau), law


class Broken:
    """A stand-in law giving a chosen torque or raising."""

    name = 'nnftsmc'
    s = (0.0, 0.0)

    def __init__(self, tau=None, exc=None):
        self.tau, self.exc, self.resets = tau, exc, 0

    def reset(self):
        self.resets += 1

    def compute(self, t, q, dq, qd, dqd, ddqd):
        if self.exc is not None:
            raise self.exc
        return self.tau


@pytest.mark.parametrize('law, counter', [
    (Broken(tau=(math.nan, 0.0)), 'nonfinite_torque'),
    (Broken(tau=(0.0, math.inf)), 'nonfinite_torque'),
    (Broken(tau=(2e4, 0.0)), 'torque_out_of_bounds'),
    (Broken(exc=OverflowError('Result too large')), 'law_errors'),
    (Broken(exc=ZeroDivisionError('float division by zero')), 'law_errors')])
def test_fault_latches_zero_torque_until_reset(scenario, law, counter):
    step = make_step(scenario)
    assert step.step(NAMES, Q, DQ, 0).kind == COMMAND
    step.law = law
    ans = step.step(NAMES, Q, DQ, 1)
    assert ans.kind == SAFE and ans.tau == SAFE_TORQUE and counter in ans.reason
    assert step.counters[counter] == 1 and step.counters['faults'] == 1
    assert step.status()[0] == 2 and counter in step.status()[1]
    law.tau, law.exc = (1.0, 2.0), None  # the law would work again: still latched
    for k in (2, 0, 1):  # a new episode (tick 0) does not clear it either
        ans = step.step(NAMES, Q, DQ, k)
        assert ans.kind == SAFE and ans.tau == SAFE_TORQUE and not ans.computed
    assert step.step(NAMES, Q, DQ, 1).kind == REPEATED and step.last_command == SAFE_TORQUE
    assert step.counters['fault_ticks'] == 3 and step.record.rows()[-1, 6] == 0.0
    step.reset()
    assert step.fault is None and step.status()[0] == 0
    assert step.step(NAMES, Q, DQ, 0).tau == (1.0, 2.0)


def test_real_divergence_latches_a_fault(scenario):
    """nnftsmc.kd = 1e6 (accepted on main, now refused), forced past validation: a fault."""
    with pytest.raises(ValueError, match='nnftsmc.kd'):
        validate_gains('nnftsmc', {'kd': 1e6})
    step = make_step(scenario)
    step.law.gains = dict(step.law.gains, kd=1e6)
    ans = step.step(NAMES, (0.5, -0.5), (0.0, 0.0), 0)
    assert ans.kind == SAFE and step.counters['torque_out_of_bounds'] == 1


def test_fault_torque_parameter(scenario):
    step = make_step(scenario, fault_torque=1.0)
    ans = step.step(NAMES, Q, DQ, 0)
    assert ans.kind == SAFE and step.fault.startswith('torque_out_of_bounds')
    ok, _, _ = step.change({'fault_torque': 1e4})
    step.reset()
    assert ok and step.step(NAMES, Q, DQ, 0).kind == COMMAND


def test_compensator_swap_between_ticks(scenario):
    step = make_step(scenario, 'ddpg_nnftsmc')

    class Const:
        version = 3

        def reset(self):
            pass

        def __call__(self, signals):
            return np.array((0.5, -0.25))

    base = step.step(NAMES, Q, DQ, 0).tau
    step.set_compensator(Const(), version=7)
    assert step.law.compensator is None
    step.reset()
    tau = step.step(NAMES, Q, DQ, 0).tau
    assert tau == (base[0] + 0.5, base[1] - 0.25) and step.version() == 7.0


def write_bad_checkpoints(directory):
    """Write a truncated, an empty and an .npy-renamed checkpoint; return their paths."""
    good = default_checkpoint_path()
    with open(good, 'rb') as f:
        data = f.read()
    paths = {}
    for name, content in (('truncated', data[:len(data) // 2]), ('empty', b''),
                          ('garbage', os.urandom(512))):
        paths[name] = os.path.join(directory, f'{name}.npz')
        with open(paths[name], 'wb') as f:
            f.write(content)
    npy = os.path.join(directory, 'array.npy')
    np.save(npy, np.arange(10.0))
    paths['npy'] = os.path.join(directory, 'array.npz')
    os.replace(npy, paths['npy'])
    return paths


def test_bad_checkpoints_refused_at_run_time(scenario, tmp_path):
    if default_checkpoint_path() is None:
        pytest.skip('no shipped checkpoint')
    step = make_step(scenario, 'ddpg_nnftsmc')
    ok, _, _ = step.change({'checkpoint': default_checkpoint_path()})
    assert ok
    step.step(NAMES, Q, DQ, 0)
    running = step.compensator
    assert running is not None
    for name, path in write_bad_checkpoints(str(tmp_path)).items():
        ok, reason, _ = step.change({'checkpoint': path, 'nnftsmc.kd': 100.0})
        assert not ok and reason.startswith(f'checkpoint {path!r} refused: '), name
        assert '\n' not in reason and step.gains['nnftsmc']['kd'] == 160.0
        assert step._pending is None and step.compensator is running
    assert step.step(NAMES, Q, DQ, 1).kind == COMMAND


def test_changes_are_atomic(scenario):
    step = make_step(scenario)
    law = step.law
    for changes in ({'nnftsmc.kd': 100.0, 'nnftsmc.eta': 3.0}, {'max_state_age': math.nan},
                    {'nnftsmc.kd': 1e6}, {'control_law': 'pid'}, {'fault_torque': -1.0},
                    {'warn_period': 'x'}):
        ok, reason, _ = step.change(changes)
        assert not ok and reason and step.law is law and step.gains['nnftsmc']['kd'] == 160.0
    ok, _, plan = step.change({'nnftsmc.kd': 100.0, 'publish_state': False})
    assert ok and step.law is law and law.gains['kd'] == 100.0
    assert plan.settings == {'publish_state': False}
    ok, _, plan = step.change({'control_law': 'rbf_smc'})
    assert ok and plan.rebuild and step.law.name == 'rbf_smc'
    ok, _, plan = step.change({'rbf_smc.nodes': 9})
    assert ok and plan.rebuild and step.law.W.shape == (9, 2)


def test_record_is_bounded():
    rec = EpisodeRecord(100, initial=4)
    rec.put(10, range(10))
    assert rec.n == 11 and np.isnan(rec.rows()[5]).all()
    with pytest.raises(IndexError):
        rec.put(100, range(10))
    rec.mark_sent(10, 1.5)
    assert rec.rows()[10, 9] == 1.5
    rec.truncate(3)
    assert rec.n == 3
    rec.put(99, range(10))
    assert len(rec._rows) == 100  # grows to the capacity, never beyond


def test_status_and_compute_percentiles(scenario):
    step = make_step(scenario)
    assert math.isnan(step.compute_percentiles()[0])
    assert step.status()[2]['compute_us_p99'] == 'none'
    for k in range(5):
        step.step(NAMES, Q, DQ, k)
    p50, p99 = step.compute_percentiles()
    assert 0.0 < p50 <= p99
    level, _, values = step.status()
    assert level == 0 and values['states'] == 5 and values['law'] == 'nnftsmc'
    previous = dict(step.counters)
    step.step(NAMES, (math.nan, 0.0), DQ, 6)
    level, message, values = step.status(previous)
    assert level == 1 and '1 states rejected' in message
    assert values['rejected_nonfinite'] == 1 and values['states_rejected'] == 1
    assert step.status(dict(step.counters))[0] == 0


@pytest.mark.parametrize('law', ['tde_nnftsmc', 'ddpg_nnftsmc'])
def test_effort_feeds_the_time_delay_estimate(scenario, law):
    """
    The state's effort (arm_sim: the torque applied over the last step) becomes tau_prev.

    In the message's joint order; an empty effort is no effort (the clamped output stays); a
    bad one (NaN, 1e300, wrong size) is ignored and counted.  Laws without a time-delay
    estimate ignore it (no count).
    """
    comp = None
    if law == 'ddpg_nnftsmc':
        from nnftsmc_ros.learning.compensator import load_compensator
        comp = load_compensator(default_checkpoint_path())
    step = make_step(scenario, law, compensator=comp)
    tau = step.step(NAMES, (1.0, -1.0), (0.0, 0.0), 0, effort=[]).tau
    limit = scenario.torque_limit
    clamped = tuple(max(-lim, min(lim, v)) for v, lim in zip(tau, limit))
    assert clamped != tau  # 1 rad off: the first command is beyond the limit
    assert step.law.tau_prev == clamped and step.counters['effort_ignored'] == 0
    for k, bad in enumerate(([math.nan, 1.0], [1e300, 0.0], [1.0, 2.0, 3.0]), start=1):
        tau = step.step(NAMES, (1.0, -1.0), (0.0, 0.0), k, effort=bad).tau
        assert step.counters['effort_ignored'] == k
        assert step.law.tau_prev == tuple(max(-lim, min(lim, v)) for v, lim in zip(tau, limit))
    # A good effort, joints named in reverse order: handed in before the law computes.
    seen = []
    original = step.law.compute

    def spy(*args):
        seen.append(step.law.tau_prev)
        return original(*args)

    step.law.compute = spy
    step.step(tuple(reversed(NAMES)), (-1.0, 1.0), (0.0, 0.0), 4, effort=[-7.5, 12.25])
    assert seen == [(12.25, -7.5)] and step.counters['effort_ignored'] == 3
    other = make_step(scenario, 'nnftsmc')
    other.step(NAMES, Q, DQ, 0, effort=[math.nan, 0.0])
    assert other.counters['effort_ignored'] == 0
