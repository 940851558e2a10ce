"""
Joint trajectories with joint_trajectory_controller's semantics, for n joints (no rclpy).

What ros2_controllers' joint_trajectory_controller (JTC, branch jazzy, ``doc/userdoc.rst`` and
``doc/trajectory.rst``) documents, and this module does:

- a trajectory is joint names plus points (positions rad, optional velocities rad/s and
  accelerations rad/s^2, ``time_from_start`` s); it starts at its start time (the message's
  ``header.stamp``, 0 = now);
- spline interpolation per segment: **linear** with positions only (q_d, dq_d; ddq_d = 0),
  **cubic** with velocities (Hermite: q_d, dq_d, ddq_d continuous in velocity), **quintic**
  with accelerations (continuous in acceleration); the q_d, dq_d, ddq_d of eq. 4-6 the laws
  take come from the spline;
- the first segment starts from the reference sampled at the start time (no jump: the
  running trajectory, the hold, or the scenario's reference), so a new trajectory replaces
  the running one from its start time on, continuous in position and velocity (cubic,
  quintic; linear keeps the position only, as JTC says);
- after the last point the reference holds its positions with zero velocity; with no
  trajectory it is the base (the hold of the start position, or the scenario's reference);
- joints are matched by name: unknown or missing joints are refused with the reason, unless
  ``allow_partial_joints_goal`` (the missing joints then hold the position they have in the
  reference at the start time);
- a path tolerance (|q - q_d| per joint, rad, while a trajectory runs) violated aborts the
  trajectory and holds the measured position (zero velocity).

A first point at ``time_from_start`` 0 (MoveIt's first point is the current state) is taken
as the start state: the reference at the start time replaces it, so it never jumps.

Refusals (:class:`TrajectoryRefused`, one line, ``counter`` names what is counted) change
nothing: an empty trajectory, wrong array lengths, NaN / Inf, times not increasing, positions
outside the joint limits, velocities above them, unknown / missing / repeated joints, a
trajectory entirely in the past, and a flood (more than ``rate`` per second over a burst of
``burst``, a token bucket on the caller's clock).
"""

from bisect import bisect_right
from dataclasses import dataclass
import math

import numpy as np

LINEAR, CUBIC, QUINTIC = 'linear', 'cubic', 'quintic'
#: Refusal counters (every one starts at 0 in :attr:`TrajectoryFollower.counters`).
REFUSALS = ('refused_empty', 'refused_lengths', 'refused_nonfinite', 'refused_times',
            'refused_limits', 'refused_joints', 'refused_past', 'refused_flood',
            'refused_no_state')
#: Other counters of :class:`TrajectoryFollower`.
EVENTS = ('accepted', 'started', 'replaced', 'finished', 'path_aborts')
#: Most points in one trajectory.
MAX_POINTS = 100_000
#: s: the largest time_from_start taken.
MAX_TIME_FROM_START = 1e6


class TrajectoryRefused(ValueError):
    """A trajectory that changes nothing: ``counter`` names the count, ``text`` says why."""

    def __init__(self, counter, text):
        """Store the counter name and the one-line reason."""
        super().__init__(text)
        self.counter = counter
        self.text = text


@dataclass(frozen=True)
class JointLimits:
    """Per joint: position limits ``lower``, ``upper`` (rad) and speed limit ``velocity``."""

    lower: tuple
    upper: tuple
    velocity: tuple

    @classmethod
    def uniform(cls, n, position, velocity):
        """Return limits |q| <= position (rad), |dq| <= velocity (rad/s) for n joints."""
        return cls((-float(position),) * n, (float(position),) * n, (float(velocity),) * n)


@dataclass(frozen=True)
class Goal:
    """
    A validated trajectory, in the model's joint order.

    ``times`` (s from start, increasing, > 0), ``positions`` / ``velocities`` /
    ``accelerations``: one tuple per point of n values, None for a joint the goal does not
    name (partial goals) and, for the derivatives, None for the whole list if not given.
    """

    kind: str
    times: tuple
    positions: tuple
    velocities: tuple = None
    accelerations: tuple = None


def _finite(values, what, counter='refused_nonfinite'):
    out = []
    for v in values:
        try:
            x = float(v)
        except (TypeError, ValueError, OverflowError):
            raise TrajectoryRefused(counter, f'refused: {what} holds {v!r}, not a number') \
                from None
        if not math.isfinite(x):
            raise TrajectoryRefused(counter, f'refused: {what} holds {x!r}')
        out.append(x)
    return out


def validate(model_joints, names, points, limits=None, allow_partial=False):
    """
    Check a trajectory and return its :class:`Goal`, or raise :class:`TrajectoryRefused`.

    ``model_joints``: the controlled joints in order; ``names``: the trajectory's joint names;
    ``points``: a sequence of (positions, velocities, accelerations, time_from_start) with
    velocities / accelerations empty when not given (all points alike); ``limits``: a
    :class:`JointLimits` or None.
    """
    model_joints = tuple(model_joints)
    names = [str(n) for n in names]
    if not names:
        raise TrajectoryRefused('refused_joints', 'refused: the trajectory names no joints')
    if len(set(names)) != len(names):
        raise TrajectoryRefused('refused_joints', f'refused: joints named twice in {names}')
    unknown = [n for n in names if n not in model_joints]
    if unknown:
        raise TrajectoryRefused('refused_joints', f'refused: unknown joints {unknown} '
                                f'(the controller has {list(model_joints)})')
    missing = [n for n in model_joints if n not in names]
    if missing and not allow_partial:
        raise TrajectoryRefused('refused_joints', f'refused: joints {missing} missing '
                                '(allow_partial_joints_goal is false)')
    points = list(points)
    if not points:
        raise TrajectoryRefused('refused_empty', 'refused: the trajectory has no points')
    if len(points) > MAX_POINTS:
        raise TrajectoryRefused('refused_lengths', f'refused: {len(points)} points, at most '
                                f'{MAX_POINTS}')
    m = len(names)
    has_v, has_a = len(points[0][1]) > 0, len(points[0][2]) > 0
    if has_a and not has_v:
        raise TrajectoryRefused('refused_lengths', 'refused: accelerations without velocities')
    order = [names.index(j) if j in names else None for j in model_joints]
    times, pos, vel, acc = [], [], [], []
    for i, (p, v, a, t) in enumerate(points):
        for what, values, given in (('positions', p, True), ('velocities', v, has_v),
                                    ('accelerations', a, has_a)):
            if len(values) != (m if given else 0):
                raise TrajectoryRefused('refused_lengths', f'refused: point {i} has '
                                        f'{len(values)} {what}, expected {m if given else 0} '
                                        '(every point alike)')
        t = _finite([t], f'point {i} time_from_start')[0]
        if not 0.0 <= t <= MAX_TIME_FROM_START:
            raise TrajectoryRefused('refused_times', f'refused: point {i} time_from_start {t} '
                                    f's outside [0, {MAX_TIME_FROM_START:g}]')
        if times and t <= times[-1]:
            raise TrajectoryRefused('refused_times', f'refused: times not increasing: point '
                                    f'{i} at {t} s after {times[-1]} s')
        p = _finite(p, f'point {i} positions')
        v = _finite(v, f'point {i} velocities')
        a = _finite(a, f'point {i} accelerations')
        for j, name in enumerate(names):
            jj = model_joints.index(name)
            if limits is not None and not limits.lower[jj] <= p[j] <= limits.upper[jj]:
                raise TrajectoryRefused('refused_limits', f'refused: point {i} {name} at '
                                        f'{p[j]} rad outside [{limits.lower[jj]:g}, '
                                        f'{limits.upper[jj]:g}]')
            if limits is not None and has_v and abs(v[j]) > limits.velocity[jj]:
                raise TrajectoryRefused('refused_limits', f'refused: point {i} {name} at '
                                        f'{v[j]} rad/s above the limit '
                                        f'{limits.velocity[jj]:g}')
        times.append(t)
        pos.append(tuple(None if o is None else p[o] for o in order))
        vel.append(tuple(None if o is None else v[o] for o in order) if has_v else None)
        acc.append(tuple(None if o is None else a[o] for o in order) if has_a else None)
    if times[0] == 0.0:  # the start state: the reference at the start time takes its place
        if len(times) == 1:
            raise TrajectoryRefused('refused_times', 'refused: a single point at '
                                    'time_from_start 0 (it would jump)')
        times, pos, vel, acc = times[1:], pos[1:], vel[1:], acc[1:]
    kind = QUINTIC if has_a else CUBIC if has_v else LINEAR
    return Goal(kind, tuple(times), tuple(pos), tuple(vel) if has_v else None,
                tuple(acc) if has_a else None)


def _coefficients(kind, T, p0, v0, a0, p1, v1, a1):
    """Return the polynomial coefficients c0..c5 of q(tau), tau in [0, T] (s)."""
    h = p1 - p0
    if kind == LINEAR:
        return (p0, h / T, 0.0, 0.0, 0.0, 0.0)
    if kind == CUBIC:
        return (p0, v0, (3.0 * h - (2.0 * v0 + v1) * T) / T ** 2,
                (-2.0 * h + (v0 + v1) * T) / T ** 3, 0.0, 0.0)
    T2 = T * T
    return (p0, v0, 0.5 * a0,
            (20.0 * h - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T2) / (2.0 * T2 * T),
            (-30.0 * h + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T2)
            / (2.0 * T2 * T2),
            (12.0 * h - 6.0 * (v1 + v0) * T + (a1 - a0) * T2) / (2.0 * T2 * T2 * T))


class Hold:
    """Hold positions ``q`` (rad) with zero velocity and acceleration."""

    def __init__(self, q):
        """Store the held positions."""
        self.q = tuple(float(x) for x in q)
        self._zero = (0.0,) * len(self.q)

    def sample(self, t):
        """Return (q, 0, 0) at any time t (s)."""
        return self.q, self._zero, self._zero


class Spline:
    """
    A goal placed in time: from ``start`` (s) and the start state (q, dq, ddq), its points.

    ``sample(t)`` is a pure function of t (the segment found by bisection, the last one
    remembered only to find it faster): before ``start`` it is the start state, after the
    last point the hold of its positions.
    """

    def __init__(self, goal, start, state):
        """Build the per-joint coefficients of every segment."""
        q0, dq0, ddq0 = (tuple(float(x) for x in s) for s in state)
        n = len(q0)
        self.kind = goal.kind
        self.start = float(start)
        fill = [q0[j] for j in range(n)]  # partial goals: a joint not named holds
        knots = [self.start] + [self.start + t for t in goal.times]
        self.knots = tuple(knots)
        self.end = knots[-1]
        segments = []
        p_prev, v_prev, a_prev = q0, dq0, ddq0
        for i in range(len(goal.times)):
            p = tuple(fill[j] if x is None else x for j, x in enumerate(goal.positions[i]))
            v = (tuple(0.0 if x is None else x for x in goal.velocities[i])
                 if goal.velocities is not None else (0.0,) * n)
            a = (tuple(0.0 if x is None else x for x in goal.accelerations[i])
                 if goal.accelerations is not None else (0.0,) * n)
            T = knots[i + 1] - knots[i]
            segments.append(tuple(_coefficients(goal.kind, T, p_prev[j], v_prev[j],
                                                a_prev[j], p[j], v[j], a[j])
                                  for j in range(n)))
            p_prev, v_prev, a_prev = p, v, a
        self.segments = tuple(segments)
        self.state = (q0, dq0, ddq0)
        self.final = Hold(p_prev)
        self._last = 0

    def sample(self, t):
        """Return (q_d, dq_d, ddq_d) at time t (s): tuples of n floats, rad, rad/s, rad/s^2."""
        if t >= self.end:
            return self.final.sample(t)
        if t < self.start:
            return self.state
        knots = self.knots
        i = self._last
        if not knots[i] <= t < knots[i + 1]:
            i = bisect_right(knots, t) - 1
            self._last = i
        tau = t - knots[i]
        q, dq, ddq = [], [], []
        for c0, c1, c2, c3, c4, c5 in self.segments[i]:
            q.append(c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5)))))
            dq.append(c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (
                4.0 * c4 + tau * 5.0 * c5))))
            ddq.append(2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5)))
        return tuple(q), tuple(dq), tuple(ddq)


class TokenBucket:
    """At most ``rate`` events per second on average, ``burst`` at once (0 rate: no limit)."""

    def __init__(self, rate, burst):
        """Start full."""
        self.rate, self.burst = float(rate), max(1.0, float(burst))
        self.tokens, self.time = self.burst, None

    def take(self, now):
        """Return True and use a token if one is left at ``now`` (s, any monotonic clock)."""
        if self.rate <= 0.0:
            return True
        if self.time is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.time) * self.rate)
        self.time = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class TrajectoryFollower:
    """
    The reference a controller follows: a base, replaced by trajectories as they come.

    Parameters
    ----------
    joint_names : sequence of str
        The controlled joints, in the order of every array.
    base : object with ``sample(t)``
        The reference without any trajectory (:class:`Hold` of the start position, or a
        scenario's reference).
    limits : JointLimits or None
    allow_partial : bool
        JTC's ``allow_partial_joints_goal``.
    path_tolerance : sequence of float or None
        rad per joint; 0 (or None) for no check.
    rate, burst : float
        Trajectories per second on average and at once (:class:`TokenBucket`).

    ``sample(t)`` (t non-decreasing between two :meth:`reset`) starts a submitted trajectory
    once t reaches its start time, from the reference sampled at that time.

    """

    def __init__(self, joint_names, base, limits=None, allow_partial=False,
                 path_tolerance=None, rate=50.0, burst=10):
        """Start on ``base``, no trajectory."""
        self.joint_names = tuple(joint_names)
        self.limits = limits
        self.allow_partial = bool(allow_partial)
        n = len(self.joint_names)
        tol = tuple(float(x) for x in (path_tolerance or (0.0,) * n))
        if len(tol) != n:
            raise ValueError(f'path_tolerance: {len(tol)} values for {n} joints')
        self.path_tolerance = tol
        self.bucket = TokenBucket(rate, burst)
        self.counters = dict.fromkeys(REFUSALS + EVENTS, 0)
        self.last_refusal = None
        self.reset(base)

    def reset(self, base):
        """Follow ``base`` again, dropping any running or pending trajectory."""
        self.active = base
        self.pending = None
        self.running = False  # a trajectory (not the base or a hold) is being followed
        self.aborted = None  # why the last trajectory was aborted

    def submit(self, names, points, start, now, clock=None):
        """
        Validate a trajectory and queue it to start at ``start`` (s; None: ``now``).

        ``now`` is the time of the last sampled tick (s, the reference's time base);
        ``clock`` (s, monotonic, default ``now``) feeds the flood limit.  Returns the
        :class:`Goal`; raises :class:`TrajectoryRefused` (counted) and then changes nothing.
        A start in the past drops the points already passed.
        """
        try:
            if not self.bucket.take(now if clock is None else clock):
                raise TrajectoryRefused('refused_flood', f'refused: more than '
                                        f'{self.bucket.rate:g} trajectories per second')
            goal = validate(self.joint_names, names, points, self.limits, self.allow_partial)
            start = now if start is None else float(start)
            if start < now:
                goal = self._drop_past(goal, now - start)
                start = now
        except TrajectoryRefused as exc:
            self.counters[exc.counter] += 1
            self.last_refusal = exc.text
            raise
        self.counters['accepted'] += 1
        self.pending = (start, goal)
        return goal

    @staticmethod
    def _drop_past(goal, passed):
        """Return ``goal`` without the points up to ``passed`` s, times shifted by it."""
        keep = [i for i, t in enumerate(goal.times) if t > passed]
        if not keep:
            raise TrajectoryRefused('refused_past', f'refused: the trajectory ended '
                                    f'{passed - goal.times[-1]:.3f} s ago')

        def part(rows):
            return None if rows is None else tuple(rows[i] for i in keep)
        return Goal(goal.kind, tuple(goal.times[i] - passed for i in keep), part(goal.positions),
                    part(goal.velocities), part(goal.accelerations))

    def sample(self, t):
        """Return (q_d, dq_d, ddq_d) at t (s), starting a pending trajectory that is due."""
        pending = self.pending
        if pending is not None and t >= pending[0]:
            start, goal = pending
            self.pending = None
            self.counters['replaced' if self.running else 'started'] += 1
            self.active = Spline(goal, start, self.active.sample(start))
            self.running, self.aborted = True, None
        if self.running and t >= self.active.end:
            self.counters['finished'] += 1
            self.active, self.running = self.active.final, False
        return self.active.sample(t)

    def check_path(self, q, qd):
        """
        Abort a running trajectory whose |q - q_d| exceeds the path tolerance; hold q.

        Returns the reason (one line) if it aborted now, else None.
        """
        if not self.running:
            return None
        for j, tol in enumerate(self.path_tolerance):
            if tol > 0.0 and not abs(q[j] - qd[j]) <= tol:
                self.aborted = (f'path tolerance: {self.joint_names[j]} |q - q_d| = '
                                f'{abs(q[j] - qd[j]):.4g} rad > {tol:g} rad; holding')
                self.counters['path_aborts'] += 1
                self.active, self.running, self.pending = Hold(q), False, None
                return self.aborted
        return None

    def status(self):
        """Return 'running', 'pending', 'aborted' or 'holding' (or following the base)."""
        if self.running:
            return 'running'
        if self.pending is not None:
            return 'pending'
        return 'aborted' if self.aborted else 'holding'


#: The keys of a point in the YAML form (scenario files, ``nnftsmc send --file``).
POINT_KEYS = ('positions', 'velocities', 'accelerations', 'time_from_start')


def parse_points(data, default_names, field='trajectory'):
    """
    Return (joint names, points) of the YAML form, for :func:`validate`.

    ``data``: {``joint_names``: [...] (optional, default ``default_names``), ``points``:
    [{``positions``, ``velocities``, ``accelerations`` (lists, the last two optional),
    ``time_from_start``}]}.  Raises ValueError naming the field (``field.points[1]: ...``).
    """
    if not isinstance(data, dict):
        raise ValueError(f'{field}: expected a mapping, got {type(data).__name__}')
    unknown = sorted(str(k) for k in set(data) - {'joint_names', 'points'})
    if unknown:
        raise ValueError(f'{field}: unknown keys {unknown}')
    names = data.get('joint_names', list(default_names))
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError(f'{field}.joint_names: expected a list of names')
    if 'points' not in data:
        raise ValueError(f'{field}.points: missing')
    if not isinstance(data['points'], list):
        raise ValueError(f'{field}.points: expected a list')
    points = []
    for i, point in enumerate(data['points']):
        where = f'{field}.points[{i}]'
        if not isinstance(point, dict):
            raise ValueError(f'{where}: expected a mapping')
        unknown = sorted(str(k) for k in set(point) - set(POINT_KEYS))
        if unknown:
            raise ValueError(f'{where}: unknown keys {unknown}')
        for key in POINT_KEYS[:3]:
            if not isinstance(point.get(key, []), list):
                raise ValueError(f'{where}.{key}: expected a list')
        if 'time_from_start' not in point:
            raise ValueError(f'{where}.time_from_start: missing')
        points.append(tuple(point.get(key, []) for key in POINT_KEYS[:3])
                      + (point['time_from_start'],))
    return names, points


def trajectory_reference(goal, start_state, start=0.0):
    """Return a scenario reference: ``goal`` from ``start_state`` at ``start`` (s)."""
    return SplineReference(Spline(goal, start, start_state))


class SplineReference:
    """A fixed trajectory as a scenario reference: ``sample(t)``, ``sample_array(t)``."""

    def __init__(self, spline):
        """Wrap a :class:`Spline`."""
        self.spline = spline
        self.joints = ()  # no sines (reporting lists a scenario's sines)

    def sample(self, t):
        """Return (q_d, dq_d, ddq_d) at t (s), tuples of n floats."""
        return self.spline.sample(t)

    def sample_array(self, t):
        """Return q_d, dq_d, ddq_d as arrays of shape (len(t), n)."""
        rows = [self.spline.sample(float(x)) for x in np.asarray(t, dtype=float).ravel()]
        return tuple(np.array([r[k] for r in rows], dtype=float).reshape(len(rows), -1)
                     for k in range(3))
