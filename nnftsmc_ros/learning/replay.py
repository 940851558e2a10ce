"""
Preallocated ring replay buffer of DDPG transitions (the experience set of section 3.2).

The buffer stores transitions (Gamma_t, a_t, r_t, Gamma_t+1, done_t) in numpy arrays
allocated once; when full, the oldest transitions are overwritten (a ring). Transitions can be
added one at a time or as a batch (one row per simulated arm), and sampling returns a
:class:`Batch` NamedTuple of numpy arrays. An optional auxiliary column per transition holds
the needed compensation a*_t (see ``doc/ddpg.md``), used by the reward and by the warm start.

No torch and no rclpy here: the trainer converts batches to tensors itself.
"""

from typing import NamedTuple, Optional

import numpy as np


class Batch(NamedTuple):
    """A sample of transitions; row i is one transition (eq. 23-25 index i)."""

    obs: np.ndarray
    """State Gamma_i, shape (n, obs_dim), float32 (normalised features)."""
    actions: np.ndarray
    """Action a_i, shape (n, act_dim), float32 (normalised, in [-1, 1])."""
    rewards: np.ndarray
    """Reward r_i, shape (n, 1), float32."""
    next_obs: np.ndarray
    """Next state Gamma_i+1, shape (n, obs_dim), float32."""
    dones: np.ndarray
    """1.0 where Gamma_i+1 is terminal (no bootstrap), else 0.0; shape (n, 1), float32."""
    aux: Optional[np.ndarray]
    """Auxiliary targets (needed compensation, normalised), shape (n, aux_dim), or None."""


class ReplayBuffer:
    """
    Ring buffer of fixed capacity with uniform random sampling.

    Parameters
    ----------
    capacity : int
        Maximum number of transitions kept; the oldest are overwritten first.
    obs_dim, act_dim : int
        Sizes of the state Gamma and of the action.
    aux_dim : int
        Size of the optional auxiliary column (0 for none).
    seed : int or None
        Seed of the sampling generator.

    """

    def __init__(self, capacity, obs_dim, act_dim, aux_dim=0, seed=None):
        if int(capacity) <= 0:
            raise ValueError('capacity must be positive, got %r' % (capacity,))
        self.capacity = int(capacity)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.aux_dim = int(aux_dim)
        self.obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((self.capacity, self.obs_dim), dtype=np.float32)
        self.actions = np.zeros((self.capacity, self.act_dim), dtype=np.float32)
        self.rewards = np.zeros((self.capacity, 1), dtype=np.float32)
        self.dones = np.zeros((self.capacity, 1), dtype=np.float32)
        self.aux = (np.zeros((self.capacity, self.aux_dim), dtype=np.float32)
                    if self.aux_dim > 0 else None)
        self.pos = 0
        self.full = False
        self.rng = np.random.default_rng(seed)

    def __len__(self):
        """Return the number of transitions stored."""
        return self.capacity if self.full else self.pos

    def add(self, obs, actions, rewards, next_obs, dones=None, aux=None):
        """
        Store one transition or a batch of transitions (leading axis = transition).

        Shapes: ``obs`` (obs_dim,) or (n, obs_dim); ``actions`` (act_dim,) or (n, act_dim);
        ``rewards`` scalar or (n,); ``dones`` like ``rewards`` (default 0); ``aux`` like
        ``actions`` with aux_dim columns. A batch larger than the capacity keeps its last
        ``capacity`` rows.
        """
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        n = obs.shape[0]
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(n, self.obs_dim)
        actions = np.asarray(actions, dtype=np.float32).reshape(n, self.act_dim)
        rewards = np.asarray(rewards, dtype=np.float32).reshape(n, 1)
        dones = (np.zeros((n, 1), dtype=np.float32) if dones is None
                 else np.asarray(dones, dtype=np.float32).reshape(n, 1))
        if self.aux is not None:
            if aux is None:
                raise ValueError('this buffer has an aux column: pass aux')
            aux = np.asarray(aux, dtype=np.float32).reshape(n, self.aux_dim)
        if n > self.capacity:
            sl = slice(n - self.capacity, n)
            obs, next_obs, actions = obs[sl], next_obs[sl], actions[sl]
            rewards, dones = rewards[sl], dones[sl]
            aux = aux[sl] if aux is not None else None
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx] = obs
        self.next_obs[idx] = next_obs
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.dones[idx] = dones
        if self.aux is not None:
            self.aux[idx] = aux
        if self.pos + n >= self.capacity:
            self.full = True
        self.pos = (self.pos + n) % self.capacity

    def sample(self, batch_size):
        """Return a :class:`Batch` of ``batch_size`` transitions drawn uniformly (replacement)."""
        size = len(self)
        if size == 0:
            raise ValueError('cannot sample from an empty replay buffer')
        idx = self.rng.integers(0, size, size=int(batch_size))
        return self.batch_at(idx)

    def batch_at(self, idx):
        """Return the transitions at storage indices ``idx`` as a :class:`Batch`."""
        return Batch(obs=self.obs[idx], actions=self.actions[idx], rewards=self.rewards[idx],
                     next_obs=self.next_obs[idx], dones=self.dones[idx],
                     aux=self.aux[idx] if self.aux is not None else None)
