"""The JTC-style trajectory core: each spline kind, start, replacement, hold, refusals."""

import math

from nnftsmc_ros.arm.joint_trajectory import (CUBIC, Hold, JointLimits, LINEAR, QUINTIC,
                                              Spline, TrajectoryFollower, TrajectoryRefused,
                                              validate)
import numpy as np
import pytest

pytestmark = pytest.mark.unit

J3 = ('a', 'b', 'c')  # three joints: nothing here assumes two
LIMITS = JointLimits.uniform(3, 3.0, 2.0)


def pt(p, v=(), a=(), t=1.0):
    """Return one point as the core takes it."""
    return (p, v, a, t)


def follower(q0=(0.0, 0.0, 0.0), **kw):
    """Return a follower holding q0."""
    return TrajectoryFollower(J3, Hold(q0), LIMITS, **kw)


def numeric_derivative(f, t, h=1e-6):
    """Return the central difference of f (a tuple-valued function) at t."""
    return np.subtract(f(t + h), f(t - h)) / (2 * h)


def test_linear_interpolates_positions_and_holds_the_last_point():
    goal = validate(J3, J3, [pt((1.0, -1.0, 0.5), t=2.0)])
    assert goal.kind == LINEAR
    s = Spline(goal, 1.0, Hold((0.0, 1.0, 0.0)).sample(0.0))
    q, dq, ddq = s.sample(2.0)  # mid segment
    assert q == pytest.approx((0.5, 0.0, 0.25))
    assert dq == pytest.approx((0.5, -1.0, 0.25))
    assert ddq == (0.0, 0.0, 0.0)
    assert s.sample(0.5)[0] == (0.0, 1.0, 0.0)  # before the start: the start state
    assert s.sample(3.0) == ((1.0, -1.0, 0.5), (0.0,) * 3, (0.0,) * 3)
    assert s.sample(100.0)[1] == (0.0,) * 3


@pytest.mark.parametrize('kind', [CUBIC, QUINTIC])
def test_cubic_and_quintic_meet_every_point_and_their_derivatives_agree(kind):
    rng = np.random.default_rng(3)
    points = []
    for i in range(4):
        p = tuple(rng.uniform(-2, 2, 3))
        v = tuple(rng.uniform(-1, 1, 3))
        a = tuple(rng.uniform(-3, 3, 3)) if kind == QUINTIC else ()
        points.append(pt(p, v, a, t=0.7 * (i + 1)))
    goal = validate(J3, J3, points, LIMITS)
    assert goal.kind == kind
    start = ((0.1, 0.2, 0.3), (0.5, -0.5, 0.0), (1.0, 0.0, -1.0))
    s = Spline(goal, 0.25, start)
    q, dq, ddq = s.sample(0.25)
    assert q == pytest.approx(start[0])
    assert dq == pytest.approx(start[1])
    if kind == QUINTIC:
        assert ddq == pytest.approx(start[2])
    for p, v, a, t in points[:-1]:
        q, dq, ddq = s.sample(0.25 + t)
        assert q == pytest.approx(p, abs=1e-12)
        assert dq == pytest.approx(v, abs=1e-11)
        if kind == QUINTIC:
            assert ddq == pytest.approx(a, abs=1e-9)
    for t in np.linspace(0.3, 2.9, 37):
        if min(abs(t - k) for k in s.knots) < 1e-3:
            continue  # cubic: the acceleration jumps at a knot
        assert s.sample(t)[1] == pytest.approx(
            numeric_derivative(lambda x: s.sample(x)[0], t), abs=1e-6)
        assert s.sample(t)[2] == pytest.approx(
            numeric_derivative(lambda x: s.sample(x)[1], t), abs=1e-5)
    assert s.sample(10.0) == (points[-1][0], (0.0,) * 3, (0.0,) * 3)


def test_no_trajectory_holds_the_start_and_the_first_segment_starts_there():
    f = follower((0.3, -0.2, 0.1))
    assert f.sample(5.0) == ((0.3, -0.2, 0.1), (0.0,) * 3, (0.0,) * 3)
    f.submit(J3, [pt((1.0, 1.0, 1.0), (0, 0, 0), (0, 0, 0), 2.0)], None, now=5.0)
    assert f.status() == 'pending'
    q, dq, ddq = f.sample(5.0)
    assert f.status() == 'running'
    assert q == pytest.approx((0.3, -0.2, 0.1)) and dq == pytest.approx((0.0,) * 3)
    assert f.sample(6.0)[0] == pytest.approx((0.65, 0.4, 0.55))  # quintic rest-to-rest mid
    assert f.sample(7.5) == ((1.0, 1.0, 1.0), (0.0,) * 3, (0.0,) * 3)
    assert f.status() == 'holding'
    assert f.counters['started'] == 1 and f.counters['finished'] == 1


def test_a_replacement_is_continuous_in_position_and_velocity():
    f = follower()
    f.submit(J3, [pt((2.0, -2.0, 1.0), (0, 0, 0), (0, 0, 0), 2.0)], None, now=0.0)
    dt = 1e-3
    ticks = np.arange(0, 4000) * dt
    qs, dqs = [], []
    for k, t in enumerate(ticks):
        if k == 700:  # mid-motion, at the tick's time (stamp 0 = now)
            f.submit(J3, [pt((-1.0, 0.5, 0.0), (0, 0, 0), (0, 0, 0), 1.5)], None, now=t)
        q, dq, _ = f.sample(t)
        qs.append(q)
        dqs.append(dq)
    jump_q = np.abs(np.diff(qs, axis=0)).max(axis=1)
    jump_dq = np.abs(np.diff(dqs, axis=0)).max(axis=1)
    assert f.counters['replaced'] == 1
    # At the switch (ticks 699 -> 700) the steps are of the size of the steps around it.
    assert jump_q[699] <= 1.5 * max(jump_q[690:699].max(), jump_q[700:710].max())
    assert jump_dq[699] <= 1.5 * max(jump_dq[690:699].max(), jump_dq[700:710].max())
    assert qs[-1] == (-1.0, 0.5, 0.0)


def test_a_start_in_the_future_keeps_the_running_one_until_then():
    f = follower()
    f.submit(J3, [pt((1.0, 1.0, 1.0), (0, 0, 0), t=1.0)], None, now=0.0)
    f.sample(0.0)
    f.submit(J3, [pt((0.0, 0.0, 0.0), (0, 0, 0), t=1.0)], 0.5, now=0.1)
    old = Spline(validate(J3, J3, [pt((1.0, 1.0, 1.0), (0, 0, 0), t=1.0)]), 0.0,
                 Hold((0.0,) * 3).sample(0))
    assert f.sample(0.4) == old.sample(0.4)
    q, dq, _ = f.sample(0.5)
    assert q == pytest.approx(old.sample(0.5)[0]) and dq == pytest.approx(old.sample(0.5)[1])
    assert f.sample(1.5)[0] == (0.0, 0.0, 0.0)


def test_a_first_point_at_time_zero_is_the_start_state_and_a_past_start_drops_points():
    goal = validate(J3, J3, [pt((9.0, 9.0, 9.0), t=0.0), pt((1.0, 1.0, 1.0), t=1.0)])
    assert goal.times == (1.0,) and goal.positions == ((1.0, 1.0, 1.0),)
    f = follower()
    f.submit(J3, [pt((1.0,) * 3, t=1.0), pt((2.0,) * 3, t=2.0)], 10.0, now=11.5)
    assert f.sample(11.5)[0] == (0.0,) * 3  # from the current reference, not a jump
    assert f.sample(12.0)[0] == pytest.approx((2.0,) * 3)
    with pytest.raises(TrajectoryRefused, match='ended'):
        f.submit(J3, [pt((1.0,) * 3, t=1.0)], 10.0, now=12.0)
    assert f.counters['refused_past'] == 1


def test_partial_goals_hold_the_joints_they_do_not_name():
    with pytest.raises(TrajectoryRefused, match=r"joints \['b'\] missing"):
        follower().submit(('c', 'a'), [pt((1.0, 2.0))], None, now=0.0)
    f = follower((0.1, 0.2, 0.3), allow_partial=True)
    f.submit(('c', 'a'), [pt((1.0, 2.0), t=1.0)], None, now=0.0)
    f.sample(0.0)
    assert f.sample(1.0)[0] == (2.0, 0.2, 1.0)  # by name: c = 1, a = 2; b holds


def test_path_tolerance_aborts_and_holds_the_measured_position():
    f = follower(path_tolerance=(0.1, 0.1, 0.0))
    f.submit(J3, [pt((1.0, 1.0, 1.0), t=1.0)], None, now=0.0)
    qd = f.sample(0.5)[0]
    assert f.check_path(qd, qd) is None
    reason = f.check_path((qd[0] - 0.2, qd[1], qd[2]), qd)
    assert 'a |q - q_d| = 0.2 rad > 0.1 rad' in reason
    assert f.sample(0.6) == ((qd[0] - 0.2, qd[1], qd[2]), (0.0,) * 3, (0.0,) * 3)
    assert f.status() == 'aborted' and f.counters['path_aborts'] == 1
    assert f.check_path((9.0,) * 3, qd) is None  # holding: nothing to abort


@pytest.mark.parametrize('names, points, counter, text', [
    (J3, [], 'refused_empty', 'no points'),
    ((), [pt(())], 'refused_joints', 'names no joints'),
    (('a', 'b', 'x'), [pt((0, 0, 0))], 'refused_joints', "unknown joints ['x']"),
    (('a', 'a', 'b'), [pt((0, 0, 0))], 'refused_joints', 'named twice'),
    (J3, [pt((0, 0))], 'refused_lengths', 'point 0 has 2 positions, expected 3'),
    (J3, [pt((0, 0, 0), (0, 0, 0)), pt((0, 0, 0), (0, 0), t=2.0)], 'refused_lengths',
     'point 1 has 2 velocities'),
    (J3, [pt((0, 0, 0), (), (0, 0, 0))], 'refused_lengths', 'accelerations without'),
    (J3, [pt((0, math.nan, 0))], 'refused_nonfinite', 'nan'),
    (J3, [pt((0, 0, 0), (0, math.inf, 0))], 'refused_nonfinite', 'inf'),
    (J3, [pt((0, 0, 0), t=math.nan)], 'refused_nonfinite', 'time_from_start'),
    (J3, [pt((0, 0, 0), t=2.0), pt((1, 1, 1), t=2.0)], 'refused_times', 'not increasing'),
    (J3, [pt((0, 0, 0), t=-1.0)], 'refused_times', 'outside'),
    (J3, [pt((0, 0, 0), t=0.0)], 'refused_times', 'single point'),
    (J3, [pt((0, 3.5, 0))], 'refused_limits', 'b at 3.5 rad outside [-3, 3]'),
    (J3, [pt((0, 0, 0), (0, 0, -2.5))], 'refused_limits', 'c at -2.5 rad/s above'),
    (J3, [pt(('x', 0, 0))], 'refused_nonfinite', 'not a number'),
])
def test_refusals_name_the_reason_and_change_nothing(names, points, counter, text):
    f = follower()
    f.submit(J3, [pt((1.0, 1.0, 1.0), t=1.0)], None, now=0.0)
    before = f.sample(0.5)
    with pytest.raises(TrajectoryRefused, match='refused') as info:
        f.submit(names, points, None, now=0.5)
    assert info.value.counter == counter and text in info.value.text
    assert '\n' not in info.value.text
    assert f.counters[counter] == 1 and f.counters['accepted'] == 1
    assert f.pending is None and f.sample(0.5) == before and f.status() == 'running'


def test_a_flood_is_refused_and_counted_then_the_bucket_refills():
    f = follower(rate=10.0, burst=3)
    ok = refused = 0
    for i in range(20):
        try:
            f.submit(J3, [pt((0.1,) * 3)], None, now=0.0, clock=100.0 + i * 1e-3)
            ok += 1
        except TrajectoryRefused as exc:
            assert exc.counter == 'refused_flood'
            refused += 1
    assert (ok, refused) == (3, 17) and f.counters['refused_flood'] == 17
    f.submit(J3, [pt((0.1,) * 3)], None, now=0.0, clock=100.5)  # 0.5 s later: refilled


def test_the_replacement_measurement_of_the_goals_tool():
    from nnftsmc_ros.tools.trajectory_goals import replacements
    jumps = replacements(20, 1e-3, seed=1, joints=J3)
    assert jumps['replacements'] == 20
    assert 0.0 < jumps['replacement_jump_qd'] <= jumps['within_jump_qd']
    assert 0.0 < jumps['replacement_jump_dqd'] <= jumps['within_jump_dqd']
    assert jumps['end_jump_qd'] < 1e-5  # the last point is at rest: the hold is smooth


def test_fuzz_any_trajectory_is_taken_or_refused_and_the_reference_stays_finite():
    rng = np.random.default_rng(11)
    f = follower(allow_partial=True)
    special = [math.nan, math.inf, -math.inf, 1e308, -1e-300, 0.0, 2.0, 'x', None]

    def value():
        return special[rng.integers(len(special))] if rng.random() < 0.02 else \
            float(rng.uniform(-2.2, 2.2))

    def array(n):
        return tuple(value() for _ in range(n))
    taken = 0
    for i in range(2000):
        names = tuple(rng.permutation(J3)[:rng.integers(1, 4)]) if rng.random() < 0.9 else \
            tuple(rng.choice(['a', 'b', 'c', 'd', ''], rng.integers(0, 5)))
        m = len(names) + int(rng.integers(-1, 2)) * (rng.random() < 0.2)
        points = []
        t = 0.0
        for _ in range(int(rng.integers(0, 5))):
            t += float(rng.uniform(-0.2, 1.0))
            points.append((array(m), array(m) if rng.random() < 0.6 else (),
                           array(m) if rng.random() < 0.3 else (),
                           value() if rng.random() < 0.05 else t))
        try:
            f.submit(names, points, None if rng.random() < 0.7 else float(rng.uniform(0, 50)),
                     now=i * 0.01, clock=i * 1.0)
            taken += 1
        except TrajectoryRefused as exc:
            assert exc.counter in f.counters and '\n' not in exc.text
        q, dq, ddq = f.sample(i * 0.01)
        assert all(math.isfinite(x) for x in q + dq + ddq)
    assert taken > 200 and f.counters['accepted'] == taken, taken
