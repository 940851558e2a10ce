"""
The phase schedule of DDPG training, written once (no torch, no rclpy).

Headless training (:mod:`.training`), training from bags (:mod:`.bag_training`) and the online
trainer (:mod:`.online`) all run the same three phases, by gradient-update count k
(0-based: update k is the (k+1)-th update):

1. ``warm``: k < warm_updates, the supervised warm start (the actor regressed on the hindsight
   u*, :meth:`.agent.DDPGAgent.bc_update`; a documented deviation, see ``doc/ddpg.md``);
2. ``critic_warmup``: the first ``critic_warmup`` DDPG updates (eq. 23-24) with the actor
   frozen; the targets are synced (eq. 26 with tau = 1) right before update k = warm_updates;
3. ``ddpg``: critic and actor (eq. 25) updates with soft targets (eq. 26).

``ddpg_updates`` (None: unbounded, the online trainer) bounds the DDPG phases; ``total`` is
then warm_updates + ddpg_updates.  Headless training counts its warm start in env ticks:
:func:`updates_in_ticks` gives the number of updates those ticks hold, so the schedule is by
update count there too.
"""

from dataclasses import dataclass

#: Phase names, in order.
WARM = 'warm'
CRITIC_WARMUP = 'critic_warmup'
DDPG = 'ddpg'
PHASES = (WARM, CRITIC_WARMUP, DDPG)


@dataclass(frozen=True)
class PhaseSchedule:
    """
    Warm start, critic warm-up, DDPG by update count (see the module docstring).

    Attributes
    ----------
    warm_updates : int
        Supervised warm-start updates (0: pure DDPG).
    critic_warmup : int
        DDPG updates with the actor frozen at the start of the DDPG phase.
    ddpg_updates : int or None
        DDPG updates in all (critic warm-up included); None: no end.

    """

    warm_updates: int
    critic_warmup: int = 0
    ddpg_updates: int = None

    def __post_init__(self):
        """Refuse negative phase lengths."""
        for name in ('warm_updates', 'critic_warmup'):
            if int(getattr(self, name)) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')
        if self.ddpg_updates is not None and int(self.ddpg_updates) < 0:
            raise ValueError(f'ddpg_updates must be >= 0, got {self.ddpg_updates!r}')

    @property
    def total(self):
        """Return warm + DDPG updates (None if the DDPG phase has no end)."""
        if self.ddpg_updates is None:
            return None
        return self.warm_updates + self.ddpg_updates

    def phase(self, k):
        """Return the phase of update k (:data:`WARM`, :data:`CRITIC_WARMUP` or :data:`DDPG`)."""
        if k < self.warm_updates:
            return WARM
        if k - self.warm_updates < self.critic_warmup:
            return CRITIC_WARMUP
        return DDPG

    def is_warm(self, k):
        """Return whether update k is a supervised warm-start update."""
        return k < self.warm_updates

    def trains_actor(self, k):
        """Return whether DDPG update k also updates the actor (eq. 25); False when warm."""
        return self.phase(k) == DDPG

    def starts_ddpg(self, k):
        """Return whether update k is the first DDPG update (sync the targets before it)."""
        return k == self.warm_updates

    def ddpg_count(self, k):
        """Return how many DDPG updates come before update k."""
        return max(0, k - self.warm_updates)

    def ends_warm(self, k):
        """Return whether update k is the last warm-start update."""
        return k + 1 == self.warm_updates

    def is_last(self, k):
        """Return whether update k is the last one (never with an unbounded DDPG phase)."""
        return self.total is not None and k + 1 == self.total

    def done(self, k):
        """Return whether the updates are over once k updates have run."""
        return self.total is not None and k >= self.total

    def to_dict(self):
        """Return the schedule as a JSON-friendly dict."""
        return {'warm_updates': int(self.warm_updates), 'critic_warmup': int(self.critic_warmup),
                'ddpg_updates': None if self.ddpg_updates is None else int(self.ddpg_updates)}


def updates_in_ticks(ticks, n_envs, batch_size, buffer_size, every):
    """
    Return the number of updates headless training runs in its first ``ticks`` env ticks.

    At tick t the replay holds min((t + 1) n_envs, buffer_size) transitions per joint; an
    update runs when it holds at least ``batch_size`` and t % ``every`` == 0
    (:func:`.training.train`).
    """
    ticks, every = int(ticks), max(1, int(every))
    if buffer_size < batch_size or n_envs <= 0 or ticks <= 0:
        return 0
    first = -(-int(batch_size) // int(n_envs)) - 1  # first tick with a full enough replay
    first = max(0, first)
    first += (-first) % every  # first such tick that is a multiple of ``every``
    if first >= ticks:
        return 0
    return (ticks - 1 - first) // every + 1
