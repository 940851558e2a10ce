"""Unit tests of the preallocated ring replay buffer (nnftsmc_ros.learning.replay)."""

from nnftsmc_ros.learning.replay import Batch, ReplayBuffer
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _rows(start, n, dim):
    return np.arange(start, start + n, dtype=np.float32)[:, None] * np.ones((1, dim))


def test_add_single_and_batch_lengths():
    """Length grows with single and batched adds up to the capacity."""
    buf = ReplayBuffer(10, 3, 1)
    assert len(buf) == 0
    buf.add(np.ones(3), [0.5], 1.0, np.zeros(3))
    assert len(buf) == 1
    buf.add(_rows(0, 4, 3), _rows(0, 4, 1), np.arange(4), _rows(1, 4, 3))
    assert len(buf) == 5
    assert not buf.full


def test_ring_wraps_and_overwrites_oldest():
    """After more than capacity adds, the buffer holds exactly the newest transitions."""
    buf = ReplayBuffer(5, 2, 1)
    for k in range(7):
        buf.add(np.full(2, k), [k], k, np.full(2, k + 1))
    assert len(buf) == 5 and buf.full
    assert sorted(buf.rewards[:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    assert buf.pos == 7 % 5
    # Slot 0 and 1 were overwritten by transitions 5 and 6.
    assert buf.obs[0, 0] == 5.0 and buf.obs[1, 0] == 6.0
    assert np.all(buf.next_obs[:, 0] == buf.obs[:, 0] + 1.0)


def test_batch_add_across_the_end_and_larger_than_capacity():
    """A batch that crosses the end wraps; one larger than the capacity keeps its tail."""
    buf = ReplayBuffer(6, 1, 1)
    buf.add(_rows(0, 4, 1), _rows(0, 4, 1), np.arange(4), _rows(0, 4, 1))
    buf.add(_rows(4, 4, 1), _rows(4, 4, 1), np.arange(4, 8), _rows(4, 4, 1))
    assert buf.full and buf.pos == 2
    assert buf.rewards[:, 0].tolist() == [6.0, 7.0, 2.0, 3.0, 4.0, 5.0]
    buf.add(_rows(100, 9, 1), _rows(0, 9, 1), np.arange(100, 109), _rows(0, 9, 1))
    assert sorted(buf.rewards[:, 0].tolist()) == list(range(103, 109))


def test_sample_shapes_types_and_consistency():
    """Samples are Batch NamedTuples of float32 arrays whose rows stay aligned."""
    buf = ReplayBuffer(50, 4, 1, aux_dim=1, seed=3)
    obs = _rows(0, 30, 4)
    buf.add(obs, obs[:, :1] * 2.0, obs[:, 0] * 3.0, obs + 1.0, aux=obs[:, :1] * 4.0)
    batch = buf.sample(64)
    assert isinstance(batch, Batch)
    assert batch.obs.shape == (64, 4) and batch.actions.shape == (64, 1)
    assert batch.rewards.shape == (64, 1) and batch.dones.shape == (64, 1)
    assert batch.aux.shape == (64, 1)
    assert batch.obs.dtype == np.float32
    key = batch.obs[:, 0]
    assert np.all(batch.actions[:, 0] == 2.0 * key)
    assert np.all(batch.rewards[:, 0] == 3.0 * key)
    assert np.all(batch.next_obs[:, 0] == key + 1.0)
    assert np.all(batch.aux[:, 0] == 4.0 * key)
    assert np.all(batch.dones == 0.0)
    # Only stored rows are drawn, and all of them eventually.
    keys = set(buf.sample(3000).obs[:, 0].tolist())
    assert keys == {float(k) for k in range(30)}


def test_sampling_is_seeded():
    """The same seed gives the same sample sequence."""
    a, b = ReplayBuffer(20, 1, 1, seed=7), ReplayBuffer(20, 1, 1, seed=7)
    for buf in (a, b):
        buf.add(_rows(0, 20, 1), _rows(0, 20, 1), np.arange(20), _rows(0, 20, 1))
    assert np.array_equal(a.sample(10).obs, b.sample(10).obs)


def test_errors():
    """Empty sampling, a missing aux column and a bad capacity are refused."""
    with pytest.raises(ValueError):
        ReplayBuffer(0, 1, 1)
    buf = ReplayBuffer(4, 1, 1, aux_dim=1)
    with pytest.raises(ValueError, match='empty'):
        buf.sample(1)
    with pytest.raises(ValueError, match='aux'):
        buf.add([0.0], [0.0], 0.0, [0.0])
