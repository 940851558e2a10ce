"""
Checks of a joint state before it reaches a control law, and the tick timeline (no rclpy).

A state is what a sensor_msgs/JointState carries: joint names, positions (rad), velocities
(rad/s) and a stamp (ns).  :func:`check_joint_state` returns (q, dq) in the order of
:data:`nnftsmc_ros.names.JOINT_NAMES` or raises :class:`Rejected` naming the counter the
rejection counts under; :class:`Timeline` decides from the tick index k whether the state is
the next tick, a republish of the last one, a new episode (k = 0), or to be rejected.

Physical bounds (the arm of Table 2 moves at a few rad/s; these are far beyond any real
state, yet far below what overflows the laws' powers |e|^gamma, eq. 11-12):

- |q| <= :data:`MAX_POSITION` = 1e3 rad (160 turns), |dq| <= :data:`MAX_VELOCITY` = 1e4 rad/s.
"""

import math

from ..names import JOINT_NAMES

#: rad; a state with |q| above this is rejected (``rejected_out_of_bounds``).
MAX_POSITION = 1e3
#: rad/s; a state with |dq| above this is rejected (``rejected_out_of_bounds``).
MAX_VELOCITY = 1e4
#: Ticks beyond the scenario's last one that are still taken: max(this, 10 % of the run).
TICK_MARGIN = 1000
#: s; a forward jump of more than this (in ticks: round(MAX_JUMP_S / dt)) over the last
#: answered tick is held back until a second state confirms the new timeline.
MAX_JUMP_S = 1.0

#: Decisions of :meth:`Timeline.classify`.
REPEAT, EPISODE, NEXT, RESYNC = 'repeat', 'episode', 'next', 'resync'


class Rejected(Exception):
    """A state that must not reach the law: ``counter`` names the count, ``text`` says why."""

    def __init__(self, counter, text):
        """Store the counter name and the one-line reason."""
        super().__init__(text)
        self.counter = counter
        self.text = text


def joint_order(names, joint_names=JOINT_NAMES, extra_ok=False):
    """
    Return the index in ``names`` of every joint of ``joint_names``, or raise :class:`Rejected`.

    ``rejected_names``: a joint missing, a name given twice, or (unless ``extra_ok``, a
    driver's joint_state_broadcaster may publish more joints than the controller drives) a
    name that is not one of ``joint_names``.
    """
    names = tuple(names)
    if names == tuple(joint_names):
        return range(len(names))
    index = {}
    for i, name in enumerate(names):
        if name in index or (name not in joint_names and not extra_ok):
            break
        index[name] = i
    else:
        if all(j in index for j in joint_names):
            return [index[j] for j in joint_names]
    raise Rejected('rejected_names', f'rejected a state naming {list(names)} '
                   f'(expected {list(joint_names)})')


def check_joint_state(names, position, velocity, joint_names=JOINT_NAMES, extra_ok=False):
    """
    Return (q, dq), rad and rad/s, in ``joint_names`` order, or raise :class:`Rejected`.

    Counters: ``rejected_size`` (not one position and one velocity per joint named; without
    ``extra_ok`` exactly one per joint of ``joint_names``), ``rejected_names``
    (:func:`joint_order`), ``rejected_nonfinite`` (NaN / Inf), ``rejected_out_of_bounds``
    (|q| > MAX_POSITION or |dq| > MAX_VELOCITY).
    """
    n = len(names) if extra_ok else len(joint_names)
    if len(position) != n or len(velocity) != n:
        raise Rejected('rejected_size', f'rejected a state with {len(position)} positions '
                       f'and {len(velocity)} velocities (expected {n} and {n})')
    if n == len(joint_names) and tuple(names) == tuple(joint_names):  # the usual order
        q, dq = tuple(position), tuple(velocity)
    else:
        order = joint_order(names, joint_names, extra_ok)
        q = tuple(position[i] for i in order)
        dq = tuple(velocity[i] for i in order)
    for x in q:  # the fast check: NaN fails every comparison
        if not abs(x) <= MAX_POSITION:
            break
    else:
        for x in dq:
            if not abs(x) <= MAX_VELOCITY:
                break
        else:
            return q, dq
    if not all(map(math.isfinite, q + dq)):
        raise Rejected('rejected_nonfinite', f'rejected a non-finite state {q}, {dq}')
    raise Rejected('rejected_out_of_bounds', f'rejected a state out of the physical '
                   f'bounds (|q| <= {MAX_POSITION:g} rad, |dq| <= {MAX_VELOCITY:g} '
                   f'rad/s): {q}, {dq}')


def check_age(stamp_ns, now_ns, max_age):
    """Raise :class:`Rejected` (``rejected_stale``) if the stamp is older than max_age s."""
    if max_age > 0.0:
        age = (now_ns - stamp_ns) * 1e-9
        if age > max_age:
            raise Rejected('rejected_stale', f'rejected a state {age:.3f} s old '
                           f'(max_state_age {max_age} s)')


def max_tick(steps):
    """Return the last tick index taken for a run of ``steps`` ticks (margin included)."""
    return int(steps) + max(TICK_MARGIN, int(steps) // 10)


class Timeline:
    """
    The decision to answer a state, from its tick index k (``round(stamp / dt_ns)``).

    - k outside [0, ``last_tick``] (the run's duration / dt + margin) -> ``rejected_tick``;
    - k equal to the last answered tick (a lockstep republish) -> :data:`REPEAT`;
    - k = 0 -> :data:`EPISODE` (a new episode);
    - last <= k <= last + ``max_jump`` -> :data:`NEXT`;
    - otherwise rejected (``rejected_stale`` when k < last, ``rejected_jump`` beyond the jump),
      unless the previous state was rejected the same way and this one follows it
      (seen <= k <= seen + max_jump): two states in a row agree on a timeline, so the last
      answered tick was the outlier -> :data:`RESYNC`.  One outlier costs at most one real
      state: the one after it.

    :meth:`classify` only decides; :meth:`accept` commits a tick that was answered.
    """

    def __init__(self, last_tick, max_jump):
        """Take the last admissible tick and the largest forward jump (ticks)."""
        self.last_tick = int(last_tick)
        self.max_jump = max(1, int(max_jump))
        self.last_k = None
        self._seen = None

    def classify(self, k, answered):
        """
        Return REPEAT, EPISODE, NEXT or RESYNC for tick k, or raise :class:`Rejected`.

        ``answered``: the last answered tick got a command (a republish gets it again).
        """
        if not 0 <= k <= self.last_tick:
            raise Rejected('rejected_tick', f'rejected a state at tick {k}: outside the run '
                           f'(ticks 0..{self.last_tick})')
        last = self.last_k
        if last is not None and k == last and answered:
            return REPEAT
        if k == 0:
            return EPISODE
        if last is None or last <= k <= last + self.max_jump:
            return NEXT
        seen, self._seen = self._seen, k
        if seen is not None and seen <= k <= seen + self.max_jump:
            return RESYNC
        if k < last:
            raise Rejected('rejected_stale', f'rejected a stale state: tick {k} after tick '
                           f'{last}')
        raise Rejected('rejected_jump', f'rejected a state at tick {k}, {k - last} ticks '
                       f'after tick {last} (more than {self.max_jump}; taken if the next '
                       f'state follows it)')

    def accept(self, k):
        """Commit tick k as the last answered one."""
        self.last_k = k
        self._seen = None

    def reset(self):
        """Forget the last tick (a new episode)."""
        self.last_k = None
        self._seen = None


class StampClock:
    """
    A real driver's timeline: tick k and time t (s) from the states' stamps (any clock).

    The first state is tick 0 at t = 0 (its stamp is the origin); a later one is tick
    k = max(last k + 1, round(t / dt)): k counts periods of dt, as arm_sim's ticks do (the
    loop delay of the commands is measured in them), and always advances.  The period, the
    stamp minus the last answered one, decides (:meth:`classify`):

    - the same stamp -> :data:`REPEAT` (a republish gets the last command again);
    - an older stamp -> ``rejected_stale`` (reordered);
    - a period below ``min_period`` -> ``rejected_period`` (too early: a duplicate driver,
      a burst);
    - a period above ``max_period`` -> ``rejected_jump`` (a gap), unless the state before
      was rejected the same way and this one follows it within the bounds -> :data:`RESYNC`
      (the driver resumed; the law continues);
    - else :data:`NEXT`.

    :meth:`accept` commits an answered state and keeps the measured periods (:meth:`summary`).
    There is no last tick: the run has no fixed length.
    """

    #: Periods kept for the p50 / p99 / max on /diagnostics.
    WINDOW = 1000

    def __init__(self, min_period, max_period, dt):
        """Take the bounds on the period and the control period dt, s."""
        self.min_ns, self.max_ns = int(min_period * 1e9), int(max_period * 1e9)
        self.dt_ns = max(1, int(round(dt * 1e9)))
        self.periods = []
        self.reset()

    def reset(self):
        """Forget the timeline: the next state is tick 0."""
        self.origin = self.last = self._seen = None
        self.k = -1

    def classify(self, stamp_ns):
        """Return (decision, k, t) for a state stamped ``stamp_ns``, or raise Rejected."""
        last = self.last
        if last is None:
            return EPISODE, 0, 0.0
        if stamp_ns == last:
            return REPEAT, self.k, (stamp_ns - self.origin) / 1e9
        period = stamp_ns - last
        since = stamp_ns - self.origin
        k, t = max(self.k + 1, (since + self.dt_ns // 2) // self.dt_ns), since / 1e9
        if period < 0:
            raise Rejected('rejected_stale', f'rejected a reordered state: stamp '
                           f'{period * 1e-9:.6f} s before the last one')
        if period < self.min_ns:
            raise Rejected('rejected_period', f'rejected a state {period * 1e-9:.6f} s after '
                           f'the last one (min_period {self.min_ns * 1e-9:g} s)')
        if period > self.max_ns:
            seen, self._seen = self._seen, stamp_ns
            if seen is not None and self.min_ns <= stamp_ns - seen <= self.max_ns:
                return RESYNC, k, t
            raise Rejected('rejected_jump', f'rejected a state {period * 1e-9:.6f} s after '
                           f'the last one (max_period {self.max_ns * 1e-9:g} s; taken if the '
                           'next state follows it)')
        return NEXT, k, t

    def accept(self, stamp_ns, k):
        """Commit an answered state at tick k."""
        if self.last is None:
            self.origin = stamp_ns
        elif k > self.k:
            self.periods.append(stamp_ns - self.last)
            if len(self.periods) > 2 * self.WINDOW:
                del self.periods[:-self.WINDOW]
        self.last, self.k, self._seen = stamp_ns, k, None

    def time(self, stamp_ns):
        """Return the time, s, of ``stamp_ns`` on this timeline (0 before the first state)."""
        return 0.0 if self.origin is None else (stamp_ns - self.origin) / 1e9

    def summary(self):
        """Return the measured period p50 / p99 / max (s; 'none' before two states)."""
        if not self.periods:
            return {'period_p50': 'none', 'period_p99': 'none', 'period_max': 'none'}
        window = sorted(self.periods[-self.WINDOW:])
        pick = [window[min(len(window) - 1, int(q * len(window)))] for q in (0.5, 0.99)]
        return {'period_p50': pick[0] * 1e-9, 'period_p99': pick[1] * 1e-9,
                'period_max': window[-1] * 1e-9}
