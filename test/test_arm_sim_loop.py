"""Unit tests of arm_sim's loop without ROS: lockstep, real time, watchdog, limits, faults."""

from dataclasses import replace
import math

from nnftsmc_ros.arm.limits import DEFAULT_TORQUE_LIMIT, MAX_VELOCITY
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.sim_loop import (ArmSimCore, FINISHED, Lockstep, PUBLISH,
                                      RealtimeSchedule, Watchdog)
from nnftsmc_ros.control.simulate import build_law, build_plant, run_episode
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def scenario(duration=0.01, **changes):
    """Return paper_default with another duration (s)."""
    return replace(load_scenario(), duration=duration, **changes)


def lockstep_core(sc=None, **kw):
    """Return a started lockstep core with state 0 published at t = 0."""
    core = ArmSimCore(sc or scenario(), 'lockstep', **kw)
    assert core.start(0.0) == PUBLISH
    core.published(0.0)
    return core


def all_finite(core):
    pos, vel, eff = core.state()
    return all(math.isfinite(v) for v in pos + vel + eff)


def test_lockstep_equals_headless_bit_for_bit():
    """The core answered by a law tick by tick is the headless loop, row for row."""
    sc = scenario(0.3, position=(0.2, -0.1))
    law = build_law(sc, 'nnftsmc')
    ref = run_episode(sc, build_law(sc, 'nnftsmc'))
    core = lockstep_core(sc)
    law.reset()
    now = 0.0
    while not core.done:
        t = core.k * sc.dt
        (q1, q2), (dq1, dq2), _ = core.state()
        qd, dqd, ddqd = sc.reference.sample(t)
        tau = law.compute(t, (q1, q2), (dq1, dq2), qd, dqd, ddqd)
        now += 1e-4
        action = core.command(list(tau), now)
        assert action == (FINISHED if core.done else PUBLISH)
        core.published(now)
    rows = core.record.rows[:core.k]
    assert core.k == sc.steps == len(ref.t)
    assert np.array_equal(rows[:, 1:3], ref.q) and np.array_equal(rows[:, 3:5], ref.dq)
    assert np.array_equal(rows[:, 5:7], ref.tau)
    assert core.counters['commands'] == sc.steps and core.counters['states'] == sc.steps + 1


def test_lockstep_handshake_and_duplicates():
    """One answer per state; a republished state's second answer is dropped once."""
    core = lockstep_core(command_timeout=0.3)
    # Before the first command the state is retried every 0.1 s, not command_timeout.
    assert core.poll(0.05) is None
    assert core.poll(0.15) == PUBLISH
    core.published(0.15)
    assert core.command([1.0, 2.0], 0.16) == PUBLISH and core.k == 1
    core.published(0.16)
    assert core.command([1.0, 2.0], 0.17) is None  # the answer to the republished state 0
    assert core.counters['duplicates_dropped'] == 1 and core.k == 1
    assert core.command([1.0, 2.0], 0.18) == PUBLISH and core.k == 2  # now it is new
    core.published(0.18)
    assert core.poll(0.18 + 0.29) is None and core.poll(0.18 + 0.31) == PUBLISH
    assert core.counters['republished'] == 2
    assert any(e[0] == 'warning' and 'publishing it again' in e[1] for e in core.events)
    # No state awaited: an extra command is not taken.
    core2 = lockstep_core()
    assert core2.command([0.0, 0.0], 0.01) == PUBLISH
    assert core2.command([0.0, 0.0], 0.02) is None and core2.k == 1


def test_lockstep_gated_start_waits_command_timeout():
    """After a start gate no early retry (a bag would get a second state 0)."""
    core = ArmSimCore(scenario(), 'lockstep', command_timeout=0.5)
    core.start(0.0, gated=True)
    core.published(0.0)
    assert core.poll(0.2) is None and core.poll(0.51) == PUBLISH


def test_commands_rejected_ignored_and_clamped():
    """Wrong length and non-finite values are rejected; beyond the limit clamped, counted."""
    core = ArmSimCore(scenario(), 'lockstep')
    assert core.command([1.0, 2.0], 0.0) is None  # not started
    assert core.counters['ignored_not_running'] == 1
    core.start(0.0)
    core.published(0.0)
    x0 = core.plant.x
    for bad in ([], [1.0], [1.0, 2.0, 3.0], [math.nan, 0.0], [0.0, -math.inf], None,
                ['a', 1.0]):
        assert core.command(bad, 0.1) is None
    assert core.counters['rejected_length'] == 4 and core.counters['rejected_nonfinite'] == 3
    assert core.k == 0 and core.plant.x == x0 and core.counters['commands'] == 0
    assert core.command([1e6, -1e30], 0.2) == PUBLISH
    assert core.applied == (400.0, -200.0) and core.counters['clamped'] == 1
    plant = build_plant(scenario())
    plant.step(400.0, -200.0)
    assert core.plant.x == plant.x and all_finite(core)


def test_torque_limit_override_and_safe_torque_clamped():
    """A torque_limit overrides the scenario's; the safe torque is clamped to it."""
    core = ArmSimCore(scenario(), 'lockstep', torque_limit=(50.0, 20.0),
                      watchdog_torque=(100.0, -100.0))
    assert core.plant.torque_limit == (50.0, 20.0) and core.safe_torque == (50.0, -20.0)
    core.set_torque_limit(None)
    assert core.plant.torque_limit == DEFAULT_TORQUE_LIMIT
    assert core.safe_torque == (100.0, -100.0)


def test_fault_latched_on_divergence_held_and_cleared():
    """With no limit a huge command diverges: fault latched, arm held, finite, reset clears."""
    sc = scenario(0.05, torque_limit=None)
    core = lockstep_core(sc, watchdog_torque=(1.0, -1.0))
    now = 0.0
    while not core.fault.active and not core.done:
        now += 1e-3
        assert core.command([5e4, -5e4], now) in (PUBLISH, FINISHED)
        assert all_finite(core)
        core.published(now)
    assert core.fault.active and core.counters['faults'] == 1
    assert 'dq' in core.fault.reason or 'non-finite' in core.fault.reason
    held = core.plant.x
    assert held[2:] == (0.0, 0.0) and all(abs(v) <= MAX_VELOCITY for v in held)
    assert [e for e in core.events if e[0] == 'error' and e[2][0] == 'fault']
    k = core.k
    core.command([1.0, 1.0], now + 1e-3)
    assert core.k == k + 1 and core.plant.x == held and core.applied == (1.0, -1.0)
    assert core.counters['fault_ticks'] >= 1
    level, message, values = core.status()
    assert level == 'ERROR' and message.startswith('fault') and values['fault'] is True
    core.begin_episode()
    assert not core.fault.active and core.k == 0 and core.plant.x == (0.0, 0.0, 0.0, 0.0)
    assert core.status()[0] in ('OK', 'WARN')


def test_torque_beyond_max_is_a_fault_never_integrated():
    """No limit set: a 1e30 N m command is a fault; the state is not touched."""
    core = lockstep_core(scenario(torque_limit=None))
    x0 = core.plant.x
    core.command([1e30, 0.0], 0.01)
    assert core.fault.active and 'tau' in core.fault.reason and core.plant.x == x0
    assert all_finite(core)


def test_realtime_schedule_catch_up_and_drop():
    """Late wake-ups step the missed periods, at most max_catch_up; the rest given up."""
    s = RealtimeSchedule(0.001, max_catch_up=3)
    s.begin(10.0)
    assert s.deadline(0) == pytest.approx(10.001)
    assert s.steps_due(10.0012, 0) == (1, 0)
    assert s.steps_due(10.0032, 0) == (3, 0)
    n, dropped = s.steps_due(10.0102, 0)
    assert (n, dropped) == (3, 7) and s.start == pytest.approx(10.007)


def test_watchdog_engages_and_releases():
    """No valid command for timeout: the safe torque; a command releases it."""
    w = Watchdog(0.05, (1.0, -1.0))
    assert w.torque(0.0) == ((1.0, -1.0), True)
    assert w.torque(0.01) == ((1.0, -1.0), None)
    w.command_in((3.0, 4.0), 0.02)
    assert w.torque(0.03) == ((3.0, 4.0), False) and not w.active
    assert w.torque(0.06) == ((3.0, 4.0), None)
    assert w.torque(0.0701) == ((1.0, -1.0), True) and w.active


def test_realtime_core_watchdog_late_ticks_and_end():
    """Real time: the safe torque until a command, counted trips, late ticks, the end."""
    core = ArmSimCore(scenario(0.01), 'realtime', watchdog_timeout=0.002,
                      watchdog_torque=(2.0, -2.0))
    core.start(0.0)
    core.published(0.0)
    assert core.realtime_tick(0.001) == PUBLISH
    assert core.applied == (2.0, -2.0) and core.counters['watchdog_trips'] == 1
    assert [e[2] for e in core.take_events() if e[2]] == [('watchdog', True)]
    assert core.events == []
    core.published(0.001)
    core.command([3.0, 4.0], 0.0015)
    assert core.realtime_tick(0.002) == PUBLISH and core.applied == (3.0, 4.0)
    assert core.record.realtime[1, 0] == 1.0
    assert core.record.realtime[1, 1] == pytest.approx(0.0005)
    core.published(0.002)
    assert core.realtime_tick(0.0052) == PUBLISH  # 3 periods at once, two of them late
    assert core.k == 5 and core.counters['late_ticks'] >= 3
    assert core.realtime_tick(0.05) == FINISHED and core.done and core.k == 10
    assert core.realtime_tick(0.06) is None


def test_warnings_rate_limited_per_kind():
    """One warning of a kind per warn_period; another kind is not held back."""
    core = lockstep_core(warn_period=1.0)
    for i in range(5):
        core.command([math.nan, 0.0], 0.1 + 0.1 * i)
    core.command([1.0], 0.7)
    core.command([math.nan, 0.0], 1.2)
    texts = [e[1] for e in core.take_events()]
    assert sum('non-finite command' in t for t in texts) == 2
    assert sum('of length' in t for t in texts) == 1
    assert core.counters['rejected_nonfinite'] == 6


def test_record_written_and_readable(tmp_path):
    """The npz record holds rows 0..k-1, the steady times and the counters."""
    core = lockstep_core(scenario(0.005))
    now = 0.0
    while not core.done:
        now += 0.001
        core.command([1.0, 2.0], now)
        core.published(now)
    path = str(tmp_path / 'rec.npz')
    core.write_record(path)
    with np.load(path) as rec:
        assert rec['rows'].shape == (5, 7) and np.isfinite(rec['rows']).all()
        assert rec['times'].shape == (6, 2) and rec['arrivals'].shape == (5,)
        assert str(rec['mode']) == 'lockstep' and '"commands": 5' in str(rec['counters'])


def test_lockstep_republish_keeps_duplicate_budget_per_tick():
    """Two republishes of one state allow two dropped duplicates, not more."""
    lock = Lockstep()
    lock.published(0.0)
    assert lock.take((1.0, 1.0), 0) == 'take'  # state 0 answered: tick 1
    lock.published(0.0)
    assert not lock.due(0.5, 1, 1.0, False)
    assert lock.due(2.0, 1, 1.0, False) and lock.due(4.0, 1, 1.0, False)  # state 1 twice more
    assert lock.take((1.0, 1.0), 1) == 'take'  # the first answer to state 1: tick 2
    lock.published(4.0)
    assert lock.take((1.0, 1.0), 2) == 'duplicate'
    assert lock.take((1.0, 1.0), 2) == 'duplicate'
    assert lock.take((1.0, 1.0), 2) == 'take'
