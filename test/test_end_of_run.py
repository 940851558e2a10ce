"""The end of a run from ``done`` messages: only at the scenario's end tick (issue 24 case 10)."""

from nnftsmc_ros.control.end_of_run import CANCELLED, EARLY, END, ENDED, EndOfRun
import pytest

pytestmark = pytest.mark.unit


def test_a_done_at_the_end_tick_ends_the_run_once():
    end = EndOfRun(50)
    for k in range(50):
        assert not end.tick(k, 1)
    assert not end.tick(50, 1)  # the final state, no done yet
    assert end.done(True, 1) == END
    assert end.done(True, 1) == ENDED  # repeated: nothing more
    assert not end.tick(50, 1)  # a republish of the final state
    assert end.early == 0


def test_an_early_done_waits_for_the_end_tick_and_false_cancels_it():
    end = EndOfRun(50)
    assert end.tick(0, 1) is False
    assert end.done(True, 1) == EARLY  # forged, at tick 0
    for k in range(1, 50):
        assert not end.tick(k, 1)  # the run goes on
    assert end.tick(50, 1)  # ends at the end tick
    assert end.done(True, 1) == ENDED  # the real done after it: no second end
    assert end.early == 1
    assert end.done(True, 2) == EARLY  # next episode: the end tick not reached in it
    assert end.done(False, 2) == CANCELLED  # arm_sim's reset
    assert not end.tick(50, 2)  # nothing waits any more
    assert end.done(True, 2) == END
    assert end.early == 2


def test_the_end_tick_of_an_older_episode_does_not_count():
    end = EndOfRun(10)
    end.tick(10, 'a')
    assert end.done(True, 'b') == EARLY
    assert not end.tick(9, 'b')
    assert end.tick(12, 'b')  # beyond the end (a margin tick) also ends it


def test_silence_ends_only_a_waiting_done_once():
    """A follower that missed the end tick: a waiting done ends the run when told it is quiet."""
    end = EndOfRun(10)
    assert not end.silence(1)  # nothing waits: silence alone ends nothing
    end.tick(3, 1)
    assert end.done(True, 1) == EARLY
    assert end.silence(1) and end.silent == 1  # arm_sim went quiet: the run ends
    assert not end.silence(1)  # once
    assert end.done(True, 1) == EARLY  # a later true of that episode waits again ...
    assert not end.silence(1)  # ... but the episode has ended already
    assert end.done(False, 2) == CANCELLED
    assert not end.silence(2)  # the reset dropped what waited
