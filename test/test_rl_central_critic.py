"""The centralised critic of the RL stage (DDPGConfig.central_critic, --rl-central-critic)."""

from nnftsmc_ros.learning import rl
from nnftsmc_ros.learning.agent import DDPGAgent, DDPGConfig
from nnftsmc_ros.learning.compensator import ActorWeights, load_checkpoint, OBS_DIM
from nnftsmc_ros.learning.replay import Batch, ReplayBuffer
from nnftsmc_ros.learning.rl import critic_observation, train_rl
from nnftsmc_ros.learning.training import TrainConfig
from nnftsmc_ros.tools.train import build_parser, main as train_main, rl_config_from_args
import numpy as np
import pytest
from rl_test_utils import actor_vector, SHORT_TRAIN, tiny_rl_config
import torch
from torch import nn

pytestmark = pytest.mark.unit

CENTRAL = DDPGConfig(central_critic=True, twin_critics=True, target_noise=0.2,
                     target_noise_clip=0.5, gamma=0.9)


def _first_linear(module):
    return [m for m in module.net if isinstance(m, nn.Linear)][0]


def _batch(n=16, width=2 * OBS_DIM, seed=0):
    rng = np.random.default_rng(seed)
    f = np.float32
    return Batch(obs=rng.normal(size=(n, width)).astype(f),
                 actions=rng.uniform(-1, 1, (n, 1)).astype(f),
                 rewards=rng.normal(size=(n, 1)).astype(f),
                 next_obs=rng.normal(size=(n, width)).astype(f), dones=np.zeros((n, 1), f),
                 aux=None)


def test_critic_input_size_and_content():
    """Central: critics see [Gamma_j, Gamma_k, a_j] (11 inputs), the actor Gamma_j (5)."""
    off = DDPGAgent(OBS_DIM, 1, CENTRAL._replace(central_critic=False), seed=0)
    on = DDPGAgent(OBS_DIM, 1, CENTRAL, seed=0)
    assert _first_linear(off.critic).in_features == OBS_DIM + 1
    for critic in (on.critic, on.critic2, on.critic_target, on.critic2_target):
        assert _first_linear(critic).in_features == 2 * OBS_DIM + 1
    assert _first_linear(on.actor).in_features == OBS_DIM
    assert _first_linear(on.actor_target).in_features == OBS_DIM
    # The stored observation of joint j: own features first, then the other joint's.
    obs = np.arange(3 * 2 * OBS_DIM, dtype=np.float32).reshape(3, 2, OBS_DIM)
    for j in range(2):
        o = critic_observation(obs, j, True)
        assert o.shape == (3, 2 * OBS_DIM)
        assert np.array_equal(o[:, :OBS_DIM], obs[:, j])
        assert np.array_equal(o[:, OBS_DIM:], obs[:, 1 - j])
        assert np.array_equal(critic_observation(obs, j, False), obs[:, j])
    # Q depends on the other joint's features; the actor does not see them.
    b = _batch()
    other = b.obs.copy()
    other[:, OBS_DIM:] += 1.0
    assert np.array_equal(on.act(b.obs), on.act(other))
    assert np.array_equal(on.act(b.obs), on.act(b.obs[:, :OBS_DIM]))
    a = torch.as_tensor(b.actions)
    with torch.no_grad():
        q, q_other = on.critic(torch.as_tensor(b.obs), a), on.critic(torch.as_tensor(other), a)
    assert not torch.allclose(q, q_other)


def test_bellman_target_twin_smoothing_on_both_joints_features():
    """Target: y = r + gamma min_i Q'_i(o', mu'(Gamma_j') + clipped noise), o' both joints."""
    agent = DDPGAgent(OBS_DIM, 1, CENTRAL, seed=1)
    b = _batch(seed=2)
    r, o2, d = (torch.as_tensor(x) for x in (b.rewards, b.next_obs, b.dones))
    torch.manual_seed(7)
    y = agent.bellman_target(r, o2, d)
    torch.manual_seed(7)
    with torch.no_grad():
        mu = agent.actor_target(o2[:, :OBS_DIM])
        noise = torch.clamp(0.2 * torch.randn_like(mu), -0.5, 0.5)
        a2 = torch.clamp(mu + noise, -1.0, 1.0)
        q = torch.minimum(agent.critic_target(o2, a2), agent.critic2_target(o2, a2))
    assert torch.allclose(y, r + 0.9 * q)
    # n-step: a per-sample discount replaces gamma.
    torch.manual_seed(7)
    disc = torch.full((16, 1), 0.5)
    assert torch.allclose(agent.bellman_target(r, o2, d, disc), r + 0.5 * q)
    info = agent.update(b, discount=np.full(16, 0.5), bc_target=np.zeros((16, 1)))
    assert np.isfinite(info.critic_loss) and np.isfinite(info.actor_loss)
    again = DDPGAgent.from_state_dict(agent.state_dict())
    assert again.config.central_critic and _first_linear(again.critic2).in_features == 11
    for p, q in zip(again.critic2.parameters(), agent.critic2.parameters()):
        assert torch.equal(p, q)


def test_off_is_the_old_stage_and_on_changes_it(monkeypatch):
    """Off (default) = the stage as before, bit for bit; on: 10-wide replay rows, k's in it."""
    start = ActorWeights.random(seed=2)
    cfg = tiny_rl_config()
    assert cfg.agent.central_critic is False and DDPGConfig().central_critic is False
    rows = []

    class Recording(ReplayBuffer):
        def add(self, obs, actions, rewards, next_obs, dones=None, aux=None):
            rows.append((self.obs_dim, np.array(obs), np.array(next_obs)))
            super().add(obs, actions, rewards, next_obs, dones, aux)

    monkeypatch.setattr(rl, 'ReplayBuffer', Recording)
    base = train_rl(cfg, start=start)
    assert rows and all(width == OBS_DIM and o.shape[1] == OBS_DIM for width, o, _ in rows)
    explicit = train_rl(tiny_rl_config(central_critic=False), start=start)
    assert np.array_equal(base.weights.to_flat()[0], explicit.weights.to_flat()[0])
    assert all(np.array_equal(actor_vector(base, j), actor_vector(explicit, j))
               for j in range(2))
    rows.clear()
    on = train_rl(tiny_rl_config(central_critic=True), start=start)
    assert rows and all(width == 2 * OBS_DIM for width, _, _ in rows)
    # Rows come in pairs (joint 1, joint 2) of the same arms and decision.
    for (_, o1, n1), (_, o2, n2) in zip(rows[0::2], rows[1::2]):
        assert np.array_equal(o1[:, :OBS_DIM], o2[:, OBS_DIM:])
        assert np.array_equal(o1[:, OBS_DIM:], o2[:, :OBS_DIM])
        assert np.array_equal(n1[:, OBS_DIM:], n2[:, :OBS_DIM])
    assert not np.array_equal(actor_vector(base, 0), actor_vector(on, 0))
    # The shipped format is unchanged: 5 inputs per actor, same flat layout.
    assert on.weights.obs_dim == OBS_DIM
    assert on.weights.to_flat()[1] == base.weights.to_flat()[1]


def test_cli_flag_reaches_the_config_and_the_metadata(tmp_path):
    """--rl-central-critic: RLConfig.agent.central_critic and the checkpoint's metadata."""
    p = build_parser()
    assert rl_config_from_args(p.parse_args([]), TrainConfig()).agent.central_critic is False
    on = rl_config_from_args(p.parse_args(['--rl-central-critic']), TrainConfig())
    assert on.agent.central_critic is True
    out = tmp_path / 'ck.npz'
    assert train_main(SHORT_TRAIN + ['--rl-central-critic', '--rl-reward-cross', '0.2', '0',
                                     '--output', str(out)]) == 0
    weights, meta = load_checkpoint(str(out))
    assert meta['rl']['config']['agent']['central_critic'] is True
    assert meta['rl']['config']['reward']['cross'] == [0.2, 0.0]
    assert weights.obs_dim == OBS_DIM
