"""Unit tests of the DDPG agent (nnftsmc_ros.learning.agent): eq. 23-27."""

import copy

from nnftsmc_ros.learning.agent import (Actor, Critic, DDPGAgent, DDPGConfig, GaussianNoise,
                                        OUNoise, soft_update)
from nnftsmc_ros.learning.replay import Batch
import numpy as np
import pytest
import torch

pytestmark = pytest.mark.unit


def test_network_sizes_match_the_paper():
    """Actor 32-64 hidden units with a bounded output; critic 32-32 (section 3.2)."""
    actor, critic = Actor(5), Critic(5)
    lin = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(5, 32), (32, 64), (64, 1)]
    lin = [m for m in critic.net if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(6, 32), (32, 32), (32, 1)]
    out = actor(torch.randn(1000, 5) * 100.0)
    assert out.abs().max() <= 1.0


def test_soft_update_against_naive_formula():
    """Eq. 26: theta' <- tau theta + (1 - tau) theta', parameter by parameter."""
    torch.manual_seed(0)
    source, target = Critic(4), Critic(4)
    before = [p.detach().clone() for p in target.parameters()]
    tau = 0.05
    soft_update(target, source, tau)
    for p_t, p_s, p_b in zip(target.parameters(), source.parameters(), before):
        naive = tau * p_s.detach() + (1.0 - tau) * p_b
        assert torch.allclose(p_t, naive, atol=1e-7)
    soft_update(target, source, 1.0)
    for p_t, p_s in zip(target.parameters(), source.parameters()):
        assert torch.equal(p_t, p_s)


def _batch(n=256, obs_dim=5, seed=0):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, obs_dim)).astype(np.float32)
    actions = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
    target = np.tanh(obs[:, :1])
    rewards = -((actions - target) ** 2).astype(np.float32)
    next_obs = rng.normal(size=(n, obs_dim)).astype(np.float32)
    return Batch(obs, actions, rewards, next_obs, np.zeros((n, 1), np.float32),
                 target.astype(np.float32))


def test_bellman_target_formula():
    """Eq. 23: y = r + gamma (1 - done) Q'(Gamma', mu'(Gamma'))."""
    agent = DDPGAgent(5, config=DDPGConfig(gamma=0.7), seed=1)
    b = _batch(8)
    dones = np.zeros((8, 1), np.float32)
    dones[3] = 1.0
    r, nxt, d = (torch.as_tensor(x) for x in (b.rewards, b.next_obs, dones))
    y = agent.bellman_target(r, nxt, d)
    with torch.no_grad():
        q = agent.critic_target(nxt, agent.actor_target(nxt))
    expected = r + 0.7 * (1.0 - d) * q
    assert torch.allclose(y, expected)
    assert torch.allclose(y[3], r[3])


def test_critic_loss_falls_on_a_fixed_batch():
    """Eq. 24: repeated critic steps on one batch reduce the MSE (actor frozen)."""
    agent = DDPGAgent(5, config=DDPGConfig(gamma=0.0), seed=0)
    batch = _batch()
    t = [torch.as_tensor(x) for x in batch[:5]]
    first = float(agent.critic_loss(*t).detach())
    for _ in range(300):
        agent.update(batch, update_actor=False)
    last = float(agent.critic_loss(*t).detach())
    assert last < 0.2 * first


def test_policy_gradient_moves_actor_towards_the_critics_optimum():
    """Eq. 25: with a critic that learned Q = -(a - tanh(x0))^2, the actor ascends it."""
    agent = DDPGAgent(5, config=DDPGConfig(gamma=0.0, actor_lr=3e-3), seed=0)
    batch = _batch(1024)
    obs = torch.as_tensor(batch.obs)
    target = torch.as_tensor(batch.aux)
    for _ in range(400):
        agent.update(batch, update_actor=False)
    with torch.no_grad():
        err0 = float(torch.mean((agent.actor(obs) - target) ** 2))
    for _ in range(400):
        info = agent.update(batch)
    with torch.no_grad():
        err1 = float(torch.mean((agent.actor(obs) - target) ** 2))
    assert np.isfinite(info.actor_loss)
    assert err1 < 0.5 * err0


def test_bc_update_fits_targets_and_sync():
    """The warm start regresses the actor on targets; sync copies into the targets."""
    agent = DDPGAgent(5, seed=0)
    b = _batch(512)
    losses = [agent.bc_update(b.obs, b.aux) for _ in range(300)]
    assert losses[-1] < 0.2 * losses[0]
    agent.sync_targets()
    x = torch.as_tensor(b.obs)
    assert torch.equal(agent.actor(x), agent.actor_target(x))


def test_act_noise_and_clip():
    """Eq. 27: a = mu + N, clipped to [-1, 1]; no noise at deployment."""
    agent = DDPGAgent(3, seed=0)
    obs = np.zeros((4, 3), np.float32)
    clean = agent.act(obs)
    assert np.array_equal(agent.act(obs, None), clean)
    noisy = agent.act(obs, np.full((4, 1), 5.0))
    assert np.all(noisy == 1.0)
    g = GaussianNoise((2,), 0.1, seed=1)
    g.reset()
    assert g().shape == (2,)
    ou = OUNoise((2,), 0.5, seed=1)
    xs = np.array([ou() for _ in range(2000)])
    assert abs(np.corrcoef(xs[:-1, 0], xs[1:, 0])[0, 1]) > 0.9  # temporally correlated
    ou.reset()
    assert np.all(ou.x == 0.0)


def test_state_dict_round_trip():
    """An agent rebuilt from its state dict acts identically."""
    agent = DDPGAgent(5, seed=4)
    agent.update(_batch(64))
    clone = DDPGAgent.from_state_dict(copy.deepcopy(agent.state_dict()))
    x = np.random.default_rng(0).normal(size=(10, 5)).astype(np.float32)
    assert np.array_equal(agent.act(x), clone.act(x))
    assert clone.updates == 1


@pytest.mark.parametrize('tau', [0.0, 0.3])
def test_update_moves_targets_by_tau(tau):
    """One update moves the critic target by eq. 26 with the configured tau."""
    agent = DDPGAgent(5, config=DDPGConfig(tau=tau), seed=2)
    before = [p.detach().clone() for p in agent.critic_target.parameters()]
    agent.update(_batch(64), update_actor=False)
    for p_t, p_s, p_b in zip(agent.critic_target.parameters(), agent.critic.parameters(),
                             before):
        assert torch.allclose(p_t, tau * p_s.detach() + (1 - tau) * p_b, atol=1e-6)


def test_td3_options_delay_clip_smooth_and_normalise():
    """Delayed actor steps, clipped gradients, target smoothing and Q scaling (all optional)."""
    config = DDPGConfig(gamma=0.5, actor_lr=3e-3, grad_clip=0.5, policy_delay=2,
                        target_noise=0.1, q_normalise=True, bc_weight=1.0)
    agent = DDPGAgent(5, config=config, seed=0)
    batch = _batch(512)
    obs = torch.as_tensor(batch.obs)
    moved = []
    for _ in range(6):
        before = [p.detach().clone() for p in agent.actor.parameters()]
        info = agent.update(batch)
        moved.append(any(not torch.equal(a, p) for a, p in zip(before, agent.actor.parameters())))
        assert np.isfinite(info.critic_loss)
    assert moved == [True, False] * 3  # the actor steps every second update only
    err0 = agent.actor_mse(batch.obs, batch.aux)
    for _ in range(300):
        agent.update(batch)
    assert agent.actor_mse(batch.obs, batch.aux) < err0
    other = copy.deepcopy(agent.actor)
    assert agent.actor_mse(batch.obs, batch.aux, other) == agent.actor_mse(batch.obs, batch.aux)
    assert np.isfinite(agent.critic_value(batch.obs))
    with torch.no_grad():
        assert agent.critic_value(batch.obs) == pytest.approx(
            float(agent.critic(obs, agent.actor(obs)).mean()), rel=1e-6)


def test_logit_bound_revives_a_saturated_actor():
    """A tanh saturated on the wrong side has no BC gradient; the logit bound gives one."""
    rng = np.random.default_rng(0)
    obs = (rng.normal(size=(512, 5)) * 50.0).astype(np.float32)
    target = np.full((512, 1), 0.9, np.float32)
    errors = {}
    for bound in (0.0, 3.0):
        agent = DDPGAgent(5, config=DDPGConfig(logit_bound=bound), seed=0)
        with torch.no_grad():
            agent.actor.net[4].bias.fill_(-100.0)  # mu = -1 exactly in float32
        first = agent.actor_mse(obs, target)
        for _ in range(300):
            agent.bc_update(obs, target)
        errors[bound] = (first, agent.actor_mse(obs, target))
    assert errors[0.0][1] == errors[0.0][0]  # stuck: zero gradient
    assert errors[3.0][1] < 0.7 * errors[3.0][0]
