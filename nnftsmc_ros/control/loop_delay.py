"""
The closed-loop delay of a controller's commands, from the state's effort echo, in ticks.

arm_sim reports in the ``effort`` of state k the torque it applied over [t_k-1, t_k),
clamped to its torque limit.  The controller keeps the commands it sent, by the tick they
answered; the applied torque is, per joint, the command that answered some state j <= k - 1
bit for bit (float64 through DDS) or, where arm_sim clamped it, a smaller torque of the same
sign (the clamp need not be known: arm_sim's ``torque_limit`` may be lower than the
scenario's).  The most recent such j gives the **loop delay** of tick k, (k - 1) - j
periods:

- 0 when every command arrives within its period (lockstep: always);
- m - 1 when only every m-th state is answered (a starved controller);
- d when the commands arrive d periods late.

A torque that matches none of the last ``history`` commands (arm_sim's watchdog or fault
torque, or a command older than that) counts as ``history`` periods (``unknown``).

Why it is watched (measured, ``doc/fleet.md``, *Loop delay*): the time-delay laws
(``tde_nnftsmc``, ``ddpg_nnftsmc``) close a stiff velocity loop (kv = 400 / 200 N m s/rad,
eq. 2 with the time-delay estimate) designed for a 1 kHz loop.  Headless, on the fleet
test's real-time scenario, a controller that answers every 4th state (delay 3) drives them
to 1,600 N m within 6 s, every 5th to 2,700, and a constant delay of 6 periods to 2,400
N m within 3 s, while NNFTSMC without the compensation (a = 0, eq. 11-12) stays at 141 N m
in every case.  So :class:`LoopDelay` tells when the loop is too slow for the compensation:
``degraded`` becomes True when the median delay of the last ``window`` answered ticks is at
least ``limit`` periods, and False again when it is at most ``recover``.  The median, not
the mean: one late answer after a stall (a hold, harmless) does not degrade.  ``limit`` 0:
measure only.
"""

from collections import deque

import numpy as np

#: Delays kept for the p50 / p99 on /diagnostics.
STATS_WINDOW = 1000


def _applied_from(tau, applied):
    """Return whether ``applied`` (N m) is command ``tau``, clamped or not, on every joint."""
    for c, a in zip(tau, applied):
        if c != a and not (a != 0.0 and (c > 0.0) == (a > 0.0) and abs(c) > abs(a)):
            return False
    return True


def _median(values):
    """Return the median of a few numbers (np.median's value; ~20x faster on 20 of them)."""
    ordered = sorted(values)
    half = len(ordered) // 2
    return float(ordered[half]) if len(ordered) % 2 else (ordered[half - 1] + ordered[half]) / 2.0


class LoopDelay:
    """
    Commands sent and the delay of those applied; the degraded flag (see the module).

    Parameters
    ----------
    limit : float
        Periods; degrade at a median delay >= limit (0: never).
    recover : float
        Periods; leave the degraded state at a median delay <= recover.
    window : int
        Answered ticks the median is taken over.
    history : int
        Commands kept (and the delay counted for an unknown torque).

    """

    def __init__(self, limit=0.0, recover=0.0, window=20, history=64):
        """Take the thresholds and the sizes; start empty."""
        self.limit = float(limit)
        self.recover = float(recover)
        self.window = max(1, int(window))
        self.history = max(2, int(history))
        self.counts = {'measured': 0, 'unknown': 0, 'degradations': 0, 'degraded_ticks': 0}
        self._stats = np.zeros(STATS_WINDOW)
        self.reset()

    def reset(self):
        """Forget the commands and the recent delays (a new episode); not degraded."""
        self._sent = deque(maxlen=self.history)
        self._recent = deque(maxlen=self.window)
        self._late = 0  # delays > 0 in _recent: none, the median is 0 without a sort
        self.degraded = False

    def sent(self, k, tau):
        """Record the command (one torque per joint, N m) that answered state k."""
        self._sent.append((k, tuple(map(float, tau))))

    def observe(self, k, applied):
        """
        Take state k's applied torque (N m, joint order); return its delay (periods) or None.

        None before any command of this episode was sent.  Updates ``degraded``.
        """
        if not self._sent:
            return None
        applied = tuple(map(float, applied))
        for j, tau in reversed(self._sent):
            if j < k and _applied_from(tau, applied):
                return self._count(k - 1 - j)
        return self._count(None)

    def observe_finite(self, k, applied):
        """
        :meth:`observe` for ``applied`` a tuple of finite floats (``step.applied_torque``'s).

        The same delay and counts, without the conversion; a command equal to ``applied``
        (lockstep: the last one) is found by one tuple compare (equal finite floats: the
        command, not clamped, for ``_applied_from`` too).
        """
        if not self._sent:
            return None
        for j, tau in reversed(self._sent):
            if j < k and (tau == applied or _applied_from(tau, applied)):
                return self._count(k - 1 - j)
        return self._count(None)

    def _count(self, delay):
        """Count a delay (None: no command matched, ``history``); update ``degraded``."""
        if delay is None:
            delay = self.history
            self.counts['unknown'] += 1
        n = self.counts['measured']
        self._stats[n % STATS_WINDOW] = delay
        self.counts['measured'] = n + 1
        recent = self._recent
        if len(recent) == recent.maxlen and recent[0]:
            self._late -= 1  # leaves the window below
        recent.append(delay)
        if delay:
            self._late += 1
        if self.limit > 0.0 and len(recent) == self.window:
            median = _median(recent) if self._late else 0.0
            if not self.degraded and median >= self.limit:
                self.degraded = True
                self.counts['degradations'] += 1
            elif self.degraded and median <= self.recover:
                self.degraded = False
        if self.degraded:
            self.counts['degraded_ticks'] += 1
        return delay

    def percentiles(self):
        """Return (p50, p99, max) of the last STATS_WINDOW delays, periods (NaN: none)."""
        n = min(self.counts['measured'], STATS_WINDOW)
        if n == 0:
            return float('nan'), float('nan'), float('nan')
        d = self._stats[:n]
        p50, p99 = np.percentile(d, (50, 99))
        return float(p50), float(p99), float(d.max())
