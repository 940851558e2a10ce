"""The loop delay from the effort echo, and the hand-over of a too-slow loop to NNFTSMC."""

import math

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.late_loop import run_late_loop
from nnftsmc_ros.control.loop_delay import LoopDelay
from nnftsmc_ros.control.simulate import build_law
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_compensator
import numpy as np
import pytest

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def scenario():
    return load_scenario()


def test_delay_of_each_pattern():
    """On time -> 0; every 3rd state answered, arriving 2 periods late -> 2; unknown -> history."""
    loop = LoopDelay(history=8)
    assert loop.observe(0, (0.0, 0.0)) is None  # nothing sent yet this episode
    for k in range(10):  # lockstep: state k+1 carries the answer to state k, clamped or not
        loop.sent(k, (1000.0 + k, -5.0 * k))
        assert loop.observe(k + 1, (45.0 if k % 2 else 400.0, -5.0 * k)) == 0
    assert loop.observe(11, (-45.0, -45.0)) == 8  # a clamp flips no sign: unknown
    loop.reset()
    for k in range(0, 30, 3):  # answered k; applied over [k+2, k+3) and on until k+5
        loop.sent(k, (float(k), 1.0))
        assert loop.observe(k + 3, (float(k), 1.0)) == 2
    assert loop.observe(40, (123.0, 4.0)) == 8 and loop.counts['unknown'] == 2
    assert loop.observe(41, (0.0, 0.0)) == 8  # arm_sim's watchdog torque
    p50, p99, dmax = loop.percentiles()
    assert p50 == 2.0 and dmax == 8.0 and loop.counts['measured'] == 23


def test_every_joint_of_a_seven_joint_arm_is_compared():
    """A command that differs from the applied torque on joint 5 of 7 alone was not applied."""
    loop = LoopDelay(history=8)
    older = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)
    newer = (1.0, 2.0, 3.0, 4.0, -5.0, 6.0, 7.0)  # joints 1-2 (and all but 5) as the older
    loop.sent(0, older)
    loop.sent(1, newer)
    assert loop.observe(2, older) == 1  # the answer to state 0, one period late
    assert loop.observe(3, newer) == 1
    assert loop.observe(4, (1.0, 2.0, 3.0, 4.0, 9.0, 6.0, 7.0)) == 8  # no command: unknown
    assert loop.counts['unknown'] == 1


def feed(loop, delays, start=0):
    """Observe ticks whose applied torque is the answer ``delay`` periods back."""
    states = []
    for i, d in enumerate(delays):
        k = start + i + 1
        loop.sent(k - 1, (float(k - 1), 0.0))
        if d > 0:
            loop.sent(k - 1 - d, (float(k - 1 - d) + 0.5, 0.0))  # an older, distinct answer
        assert loop.observe(k, (float(k - 1 - d) + (0.5 if d else 0.0), 0.0)) == d
        states.append(loop.degraded)
    return states


def test_degrades_on_the_median_and_recovers_at_zero():
    """Median >= limit over the window degrades; one late answer does not; median 0 recovers."""
    loop = LoopDelay(limit=2.0, window=10, history=64)
    assert not any(feed(loop, [0] * 9 + [30] + [0] * 20))  # a stall: one late answer
    states = feed(loop, [2] * 12, start=30)
    assert states.index(True) == 5 and states[-1]  # the 6th of 10 makes the median 2
    assert loop.counts['degradations'] == 1
    states = feed(loop, [1] * 12, start=42)
    assert all(states)  # delay 1 is not "back": recover at median 0
    states = feed(loop, [0] * 12, start=54)
    assert not states[-1] and loop.counts['degradations'] == 1
    off = LoopDelay(limit=0.0, window=10)
    assert not any(feed(off, [5] * 30))


@pytest.mark.parametrize('law', ['tde_nnftsmc', 'ddpg_nnftsmc'])
def test_forget_estimate_restarts_the_time_delay_estimate(scenario, law):
    """After forget_estimate the next estimate is 0, as on the first tick after a reset."""
    comp = load_compensator(default_checkpoint_path()) if law == 'ddpg_nnftsmc' else None
    tested = build_law(scenario, law, None, comp)
    tested.reset()
    args = (0.1, (0.3, -0.2), (0.5, 0.1), (0.2, -0.1), (0.0, 0.2), (1.0, -1.0))
    holder = comp if comp is not None else tested
    tested.compute(*args)
    tested.set_applied(50.0, -20.0)
    tested.compute(*args)
    assert holder.d_hat != (0.0, 0.0)
    tested.forget_estimate()
    tested.compute(*args)
    assert holder.d_hat == (0.0, 0.0)


def run_starved(scenario, law, every, late, max_loop_delay, seconds=3.0):
    """Return (peak N m, RMS error per joint rad, step) of the late loop (control/late_loop)."""
    comp = load_compensator(default_checkpoint_path()) if law == 'ddpg_nnftsmc' else None
    r = run_late_loop(scenario, law, every, late, max_loop_delay, seconds, comp)
    return r.peak_torque, r.rms_error, r.step


@pytest.mark.parametrize('law', ['tde_nnftsmc', 'ddpg_nnftsmc'])
def test_a_starved_loop_runs_without_the_compensation(scenario, law):
    """
    Every 4th state answered, 3 periods late: the stiff time-delay loop oscillates.

    With max_loop_delay 2 the step measures delay 3 and hands over to NNFTSMC (WARN on
    /diagnostics): the peak torque is not higher and the worse joint's RMS error is at least
    20 % lower than without the hand-over (paper default, 3 s, measured: ddpg_nnftsmc 887 vs
    1,760 N m, 0.163 vs 0.234 rad; tde_nnftsmc 524 vs 536 N m, 0.155 vs 0.361 rad).
    """
    peak_off, err_off, _ = run_starved(scenario, law, 4, 3, 0.0)
    peak_on, err_on, step = run_starved(scenario, law, 4, 3, 2.0)
    assert step.loop.degraded and step.loop.counts['degradations'] == 1
    level, message, values = step.status()
    assert level == 1 and 'NNFTSMC' in message and values['loop_delay_p50'] == 3.0
    assert values['loop_delay_degraded_ticks'] > 0.9 * values['loop_delay_measured']
    seen = (peak_on, peak_off, err_on, err_off)
    assert peak_on <= peak_off and max(err_on) < 0.8 * max(err_off), seen


def test_on_time_loop_is_untouched(scenario):
    """Every state answered on time: delay 0 throughout, the same torques as with it off."""
    runs = [run_starved(scenario, 'ddpg_nnftsmc', 1, 0, limit, seconds=1.0)
            for limit in (0.0, 2.0)]
    (peak_a, err_a, a), (peak_b, err_b, b) = runs
    assert b.loop.counts['degradations'] == 0 and b.loop.counts['degraded_ticks'] == 0
    assert b.loop.percentiles()[2] == 0.0 and b.loop.counts['unknown'] == 0
    assert peak_a == peak_b and np.array_equal(err_a, err_b)
    assert math.isfinite(peak_b)
