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


def check_joint_state(names, position, velocity, joint_names=JOINT_NAMES):
    """
    Return (q, dq), rad and rad/s, in ``joint_names`` order, or raise :class:`Rejected`.

    Counters: ``rejected_size`` (not exactly 2 positions and 2 velocities),
    ``rejected_names`` (names other than the two joints, in either order),
    ``rejected_nonfinite`` (NaN / Inf), ``rejected_out_of_bounds`` (|q| > MAX_POSITION or
    |dq| > MAX_VELOCITY).
    """
    if len(position) != 2 or len(velocity) != 2:
        raise Rejected('rejected_size', f'rejected a state with {len(position)} positions '
                       f'and {len(velocity)} velocities (expected 2 and 2)')
    if len(names) != 2:
        raise Rejected('rejected_names', f'rejected a state naming {list(names)}')
    if names[0] == joint_names[0] and names[1] == joint_names[1]:
        q, dq = (position[0], position[1]), (velocity[0], velocity[1])
    elif names[0] == joint_names[1] and names[1] == joint_names[0]:
        q, dq = (position[1], position[0]), (velocity[1], velocity[0])
    else:
        raise Rejected('rejected_names', f'rejected a state naming {list(names)} '
                       f'(expected {list(joint_names)})')
    if not (math.isfinite(q[0]) and math.isfinite(q[1]) and math.isfinite(dq[0])
            and math.isfinite(dq[1])):
        raise Rejected('rejected_nonfinite', f'rejected a non-finite state {q}, {dq}')
    if (abs(q[0]) > MAX_POSITION or abs(q[1]) > MAX_POSITION or abs(dq[0]) > MAX_VELOCITY
            or abs(dq[1]) > MAX_VELOCITY):
        raise Rejected('rejected_out_of_bounds', f'rejected a state out of the physical '
                       f'bounds (|q| <= {MAX_POSITION:g} rad, |dq| <= {MAX_VELOCITY:g} '
                       f'rad/s): {q}, {dq}')
    return q, dq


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
