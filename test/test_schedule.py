"""The phase schedule shared by headless, bag and online training (plain pytest)."""

from nnftsmc_ros.learning.schedule import (CRITIC_WARMUP, DDPG, PhaseSchedule,
                                           updates_in_ticks, WARM)
from nnftsmc_ros.learning.training import quick_config, TrainConfig, training_schedule
import pytest

pytestmark = pytest.mark.unit


def test_phases_by_update_count():
    """Warm start, then the critic warm-up with the actor frozen, then full DDPG."""
    s = PhaseSchedule(3, 2, 4)
    assert [s.phase(k) for k in range(7)] == [WARM] * 3 + [CRITIC_WARMUP] * 2 + [DDPG] * 2
    assert [k for k in range(7) if s.starts_ddpg(k)] == [3]
    assert [k for k in range(7) if s.trains_actor(k)] == [5, 6]
    assert [k for k in range(7) if s.ends_warm(k)] == [2]
    assert [k for k in range(10) if s.is_last(k)] == [6]
    assert s.total == 7 and s.done(7) and not s.done(6)
    assert s.ddpg_count(2) == 0 and s.ddpg_count(5) == 2


def test_unbounded_and_pure_ddpg():
    """No DDPG length: never done; warm_updates 0: DDPG from the first update."""
    s = PhaseSchedule(0, 1)
    assert s.total is None and not s.done(10 ** 9) and not s.is_last(5)
    assert s.starts_ddpg(0) and s.phase(0) == CRITIC_WARMUP and s.phase(1) == DDPG
    with pytest.raises(ValueError, match='critic_warmup'):
        PhaseSchedule(1, -1)


def _simulated_updates(ticks, n_envs, batch, buffer_size, every):
    """Count the updates the way training.train does, tick by tick."""
    stored = updates = 0
    for tick in range(ticks):
        stored = min(stored + n_envs, buffer_size)
        if stored >= batch and tick % every == 0:
            updates += 1
    return updates


@pytest.mark.parametrize('n_envs,batch,buffer_size,every', [
    (64, 256, 200000, 2), (16, 128, 20000, 2), (5, 128, 1000, 3), (300, 256, 1000, 1),
    (1, 4, 3, 1), (7, 7, 100, 4)])
def test_updates_in_ticks_matches_the_training_loop(n_envs, batch, buffer_size, every):
    """The closed form equals the loop's count for every tick budget."""
    for ticks in range(0, 60):
        assert updates_in_ticks(ticks, n_envs, batch, buffer_size, every) == \
            _simulated_updates(ticks, n_envs, batch, buffer_size, every), ticks


def test_headless_schedule_of_the_shipped_config():
    """The shipped run (6000 warm + 6000 DDPG ticks) has 2998 warm and 3000 DDPG updates."""
    s = training_schedule(TrainConfig())
    assert (s.warm_updates, s.ddpg_updates, s.critic_warmup) == (2998, 3000, 1000)
    q = training_schedule(quick_config())
    assert q.total == _simulated_updates(1700, 16, 128, 20000, 2)
