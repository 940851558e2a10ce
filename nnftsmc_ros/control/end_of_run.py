"""
When a ``done`` message may end a run: only at the scenario's end time (no rclpy).

``/arm_sim/done`` is a latched std_msgs/Bool that anyone on the domain may publish
(doc/threat_model.md).  Whoever follows it (the controller node, the bringup monitor) ends a
run only once the simulator's own stamps have reached the scenario's end: the final state is
stamped ``steps * dt`` (tick ``steps`` = duration / dt), and the follower has taken a state of
tick >= ``steps`` in the current episode.  A ``true`` that comes earlier (a forged one, or the
real one overtaking the final state) waits for that tick (counted in :attr:`EndOfRun.early`),
``false`` (arm_sim's reset) cancels it, and a run ends at most once per episode (a repeated
``true`` ends nothing more).  The caller names the episode (any value that changes when a new
episode starts, e.g. the controller's ``episodes`` counter).
"""

from typing import Hashable

#: s without any state from the simulator after which a waiting ``done`` ends the run
#: (:meth:`EndOfRun.silence`; above arm_sim's 1 s ``command_timeout``).
QUIET_S = 2.0
#: What :meth:`EndOfRun.done` decided.
END, EARLY, CANCELLED, ENDED = 'end', 'early', 'cancelled', 'ended'


class EndOfRun:
    """The end of a run from ``done`` messages and the ticks taken (see the module text)."""

    def __init__(self, end_tick: int):
        """Take the final state's tick index (the scenario's steps = duration / dt)."""
        self.end_tick = int(end_tick)
        self.early = 0  # done messages that came before the end tick
        self.silent = 0  # runs ended by a waiting done once the simulator was quiet
        self._reached = None  # the episode in which a tick >= end_tick was taken
        self._ended = None  # the episode whose run has ended
        self._pending = False

    def tick(self, k: int, episode: Hashable) -> bool:
        """Note a taken state of tick ``k``; return True when a waiting ``done`` ends it now."""
        if k < self.end_tick:
            return False
        self._reached = episode
        if self._pending:
            self._pending = False
            return self._end(episode)
        return False

    def done(self, value: bool, episode: Hashable) -> str:
        """
        Follow one ``done`` message; return what it does.

        :data:`END`: the run ends now; :data:`EARLY`: it waits for the end tick (counted);
        :data:`CANCELLED`: ``false``, a waiting one is dropped; :data:`ENDED`: this episode's
        run has already ended.
        """
        if not value:
            self._pending = False
            return CANCELLED
        if self._reached == episode:
            return END if self._end(episode) else ENDED
        self._pending = True
        self.early += 1
        return EARLY

    def silence(self, episode: Hashable) -> bool:
        """
        End the run on a waiting ``done`` once the simulator has gone quiet; return whether.

        For a follower that may miss states (the bringup monitor, not the controller, which
        answers every one): the caller calls it after :data:`QUIET_S` without any state from
        the simulator.  A running simulator publishes a state at least every
        ``command_timeout`` (1 s: lockstep republishes an unanswered one), so a forged
        ``done`` ends nothing while it runs.
        """
        if not self._pending:
            return False
        self._pending = False
        self.silent += 1
        return self._end(episode)

    def _end(self, episode: Hashable) -> bool:
        if self._ended == episode:
            return False
        self._ended = episode
        return True
