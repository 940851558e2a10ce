"""
Limits of the simulated arm: joint torque limits, state bounds and the fault latch (no rclpy).

Like ros2_control's effort limits, every joint has a torque limit; a command beyond it is
clamped (and counted), never integrated raw.  The default is :data:`DEFAULT_TORQUE_LIMIT` =
(400, 200) N m, the compensator's design bounds a_max (doc/ddpg.md): the largest torques the
learned law is designed to add, and far above what any of the five laws needs to track the
scenarios once past the first milliseconds (their t = 0 spikes are the exception).

A state or a torque beyond the bounds below is physically meaningless for this arm (a 1 m link
at 1,000 rad/s has a tip speed of 1 km/s): the simulation has diverged.  arm_sim latches a
fault then (:class:`FaultLatch`) instead of publishing such a state, or NaN.
"""

import math

#: N m per joint (joint1, joint2): the default torque limit of the paper arm's scenarios.
DEFAULT_TORQUE_LIMIT = (400.0, 200.0)
#: N m: the largest torque limit accepted, and a torque beyond it is a fault (no limit set).
MAX_TORQUE = 1e5
#: rad: a joint position beyond +/- this is a fault (about 16,000 turns).
MAX_POSITION = 1e5
#: rad/s: a joint velocity beyond +/- this is a fault.
MAX_VELOCITY = 1e3

#: The paper arm's joint count (a URDF arm's is its model's ``n``).
N_JOINTS = 2


def _finite_number(value, field):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{field}: expected a number, got {value!r}')
    try:
        value = float(value)
    except OverflowError:  # an int beyond the float range (YAML has no size limit)
        raise ValueError(f'{field}: must be finite, got a too large integer') from None
    if not math.isfinite(value):
        raise ValueError(f'{field}: must be finite, got {value!r}')
    return value


def parse_torque_limit(value, field='torque_limit', n=N_JOINTS):
    """
    Return a torque limit as a per-joint tuple (N m), from a number or a list of ``n`` numbers.

    Each limit must be finite, > 0 and <= :data:`MAX_TORQUE`.  ``None`` stays None (no limit).
    ``n`` None (the joint count not known yet, e.g. arm_sim's parameter schema): a list of any
    length >= 1 passes as a tuple and a number as a float.  Raises ValueError naming ``field``
    otherwise.
    """
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        if (n is not None and len(value) != n) or not value:
            count = 'n >= 1' if n is None else n
            raise ValueError(f'{field}: expected a number or a list of {count} numbers, '
                             f'got {value!r}')
        limits = tuple(_finite_number(v, f'{field}[{j}]') for j, v in enumerate(value))
        names = [f'{field}[{j}]' for j in range(len(value))]
    else:
        limits = (_finite_number(value, field),) * (1 if n is None else n)
        names = [field] * len(limits)
    for name, limit in zip(names, limits):
        if not 0.0 < limit <= MAX_TORQUE:
            raise ValueError(f'{name}: must be > 0 and <= {MAX_TORQUE:g} N m, got {limit!r}')
    if n is None and not isinstance(value, (list, tuple)):
        return limits[0]
    return limits


def clamp_torque(tau1, tau2, limit):
    """Return ((tau1, tau2) clamped to +/- limit per joint, whether any was clamped)."""
    tau1, tau2 = float(tau1), float(tau2)
    if limit is None:
        return (tau1, tau2), False
    l1, l2 = limit
    out = (min(max(tau1, -l1), l1), min(max(tau2, -l2), l2))
    return out, out != (tau1, tau2)


def _fmt(values):
    return ', '.join(f'{v:.6g}' for v in values)


def within(values, bound):
    """
    Return whether every |v| of ``values`` is at most ``bound`` (a NaN never is).

    The fast check of :func:`state_fault`, :func:`torque_fault` and the controller's
    ``applied_torque``.  A plain loop: a third of ``all(map(le, map(abs, values), ...))``'s
    time on 7 values (its iterators cost more than the loop).
    """
    for v in values:
        if not abs(v) <= bound:
            return False
    return True


def state_fault(x):
    """
    Return why the state (q_1 .. q_n, dq_1 .. dq_n) is a fault (non-finite, out of bounds).

    None if it is not.  Positions in rad, velocities in rad/s.
    """
    n = len(x) // 2
    q, dq = x[:n], x[n:]
    # NaN fails every comparison: a non-finite value never passes.
    if within(q, MAX_POSITION) and within(dq, MAX_VELOCITY):
        return None
    if not all(math.isfinite(v) for v in x):
        return f'non-finite state {tuple(x)}'
    if any(abs(v) > MAX_POSITION for v in q):
        return f'|q| beyond {MAX_POSITION:g} rad: q = ({_fmt(q)})'
    return f'|dq| beyond {MAX_VELOCITY:g} rad/s: dq = ({_fmt(dq)})'


def torque_fault(tau):
    """Return why an applied torque (n values, N m) is a fault (non-finite, too large), or None."""
    if within(tau, MAX_TORQUE):
        return None
    if not all(math.isfinite(v) for v in tau):
        return f'non-finite torque {tuple(tau)}'
    return f'|tau| beyond {MAX_TORQUE:g} N m: tau = {tuple(tau)}'


class FaultLatch:
    """
    A latched fault: set by the first fault, kept until :meth:`clear` (arm_sim's ``~/reset``).

    ``active``: latched now; ``reason`` and ``tick``: of the fault that latched; ``count``:
    faults latched since construction (a fault while latched is not counted again).
    """

    def __init__(self):
        """Start cleared."""
        self.active = False
        self.reason = None
        self.tick = None
        self.count = 0

    def trip(self, reason, tick):
        """Latch ``reason`` at ``tick``; return True if this latched it (it was clear)."""
        if self.active:
            return False
        self.active, self.reason, self.tick = True, str(reason), int(tick)
        self.count += 1
        return True

    def clear(self):
        """Clear the latch (the count stays)."""
        self.active, self.reason, self.tick = False, None, None
