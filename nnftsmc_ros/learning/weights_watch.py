"""
Notice a weights subscription that stopped receiving while the trainer publishes newer ones.

The trainer's weights are latched (reliable, transient local, keep last 1).  After a network
partition that heals, a reader normally gets the newest weights within a few milliseconds.
On this machine the trainer's Fast DDS writer (2.14.5, asynchronous publication) sometimes
stops sending data to one reader after the heal while the rest of the traffic flows
(`doc/fleet.md`, "Faults measured"): that actor then runs its last weights for good.  The
remedy a node can apply is to make a new reader: the writer matches it as a new reader and
hands it the latched sample, as it does for any late joiner.

The trainer says in its status (``/trainer/status``: ``epoch``, ``version``) which weights
it published last.  :class:`WeightsWatch` compares that with the newest authentic weights
the subscription delivered and asks for a new subscription when the actor has stayed behind
for ``stale_after`` seconds while the trainer was heard.  Requests are spaced by a backoff
that doubles up to ``backoff_max`` (a gate that refuses the new weights, or a fault the new
reader does not mend, does not make it churn) and starts again at ``stale_after`` once the
actor has caught up.  The status is not authenticated: a forged one can make the actor
resubscribe, at most once per backoff, which costs a re-delivery of the latched weights and
nothing else (the weight gate still decides what runs).

No rclpy here: times are seconds of any monotonic clock, keys are ``(epoch, version)``.
"""

import math


def behind(heard, announced):
    """
    Return whether ``announced`` (epoch, version) is newer than ``heard`` (or None).

    An ``epoch`` of -1 in ``heard`` (unsigned weights carry none) compares versions only.
    """
    if announced is None:
        return False
    if heard is None:
        return True
    if heard[0] < 0:
        return announced[1] > heard[1]
    return tuple(announced) > tuple(heard)


class WeightsWatch:
    """
    Decide when a weights subscription should be made anew (see the module docstring).

    Parameters
    ----------
    stale_after : float
        Seconds the actor may stay behind the announced weights; 0 or inf: never resubscribe.
    backoff_max : float
        Longest spacing of two requests, s.

    """

    def __init__(self, stale_after=2.0, backoff_max=30.0):
        stale_after = float(stale_after)
        backoff_max = float(backoff_max)
        if math.isnan(stale_after) or stale_after < 0:
            raise ValueError(f'stale_after must be >= 0 s, got {stale_after!r}')
        if math.isnan(backoff_max) or backoff_max <= 0:
            raise ValueError(f'backoff_max must be > 0 s, got {backoff_max!r}')
        self.enabled = 0 < stale_after < math.inf
        self.stale_after = stale_after
        self.backoff_max = max(backoff_max, stale_after) if self.enabled else backoff_max
        self.heard = None       # newest authentic (epoch, version) delivered
        self.announced = None   # newest (epoch, version) the trainer said it published
        self.behind_since = None
        self.next_allowed = -math.inf
        self.backoff = stale_after
        self.requests = 0

    def on_weights(self, key):
        """Note an authentic weight message (any verdict of the gate) of ``key``."""
        key = tuple(key)
        if self.heard is None or behind(self.heard, key):
            self.heard = key
        if not behind(self.heard, self.announced):
            self.behind_since = None
            self.backoff = self.stale_after

    def on_announce(self, key, now):
        """
        Note the trainer's newest published ``key`` at time ``now`` (s).

        Returns True when the subscription should be made anew now (counted in ``requests``).
        """
        self.announced = tuple(key)  # the latest status, not the largest: a forged one passes
        if not self.enabled or not behind(self.heard, self.announced):
            self.behind_since = None
            return False
        if self.behind_since is None:
            self.behind_since = now
            return False
        if now - self.behind_since < self.stale_after or now < self.next_allowed:
            return False
        self.requests += 1
        self.next_allowed = now + self.backoff
        self.backoff = min(2.0 * self.backoff, self.backoff_max)
        self.behind_since = now
        return True

    def behind_for(self, now):
        """Return the seconds the actor has been behind the announced weights (0: not)."""
        return 0.0 if self.behind_since is None else max(0.0, now - self.behind_since)
