"""Larger critics of the RL stage (DDPGConfig.critic_hidden, train --rl-critic-hidden)."""

from nnftsmc_ros.learning.agent import CRITIC_HIDDEN, DDPGAgent, DDPGConfig
from nnftsmc_ros.learning.compensator import ActorWeights, load_checkpoint, OBS_DIM
from nnftsmc_ros.learning.rl import train_rl
from nnftsmc_ros.learning.training import TrainConfig
from nnftsmc_ros.tools.train import build_parser, main as train_main, rl_config_from_args
import numpy as np
import pytest
from rl_test_utils import actor_vector, SHORT_TRAIN, tiny_rl_config
from torch import nn

pytestmark = pytest.mark.unit


def _sizes(module):
    """Return the (in, out) sizes of the Linear layers of ``module``."""
    return [(m.in_features, m.out_features) for m in module.net if isinstance(m, nn.Linear)]


def test_cli_sizes_reach_both_critics_and_not_the_actor():
    """--rl-critic-hidden 64 48: critic, twin and targets 6-64-48-1; the actor stays 5-32-64-1."""
    args = build_parser().parse_args(['--rl-critic-hidden', '64', '48'])
    cfg = rl_config_from_args(args, TrainConfig())
    assert cfg.agent.critic_hidden == (64, 48)
    assert cfg.agent.twin_critics is True
    agent = DDPGAgent(OBS_DIM, 1, cfg.agent, seed=0)
    want = [(OBS_DIM + 1, 64), (64, 48), (48, 1)]
    for critic in (agent.critic, agent.critic2, agent.critic_target, agent.critic2_target):
        assert _sizes(critic) == want
    assert _sizes(agent.actor) == [(OBS_DIM, 32), (32, 64), (64, 1)]
    central = DDPGAgent(OBS_DIM, 1, cfg.agent._replace(central_critic=True), seed=0)
    assert _sizes(central.critic)[0] == (2 * OBS_DIM + 1, 64)


def test_larger_critic_trains_and_keeps_the_weight_format():
    """A short stage with 48-40 critics: critics of that size, another actor, the same layout."""
    start = ActorWeights.random(seed=2)
    base = train_rl(tiny_rl_config(), start=start)
    big = train_rl(tiny_rl_config(critic_hidden=(48, 40)), start=start)
    for j in range(2):
        assert _sizes(big.agents[j].critic) == [(OBS_DIM + 1, 48), (48, 40), (40, 1)]
        assert _sizes(base.agents[j].critic) == [(OBS_DIM + 1, 32), (32, 32), (32, 1)]
    assert not np.array_equal(actor_vector(base, 0), actor_vector(big, 0))
    assert big.weights.hidden == base.weights.hidden == (32, 64)
    assert big.weights.to_flat()[1] == base.weights.to_flat()[1]


def test_default_is_the_papers_critic_bit_for_bit():
    """Without the option: (32, 32), and the stage equals one with (32, 32) named, bit for bit."""
    assert CRITIC_HIDDEN == (32, 32) and DDPGConfig().critic_hidden == (32, 32)
    default = rl_config_from_args(build_parser().parse_args([]), TrainConfig())
    assert default.agent.critic_hidden == (32, 32)
    start = ActorWeights.random(seed=3)
    a = train_rl(tiny_rl_config(), start=start)
    b = train_rl(tiny_rl_config(critic_hidden=(32, 32)), start=start)
    assert np.array_equal(a.weights.to_flat()[0], b.weights.to_flat()[0])
    assert all(np.array_equal(actor_vector(a, j), actor_vector(b, j)) for j in range(2))


@pytest.mark.parametrize('values', [['0', '32'], ['32', '-1'], ['32'], ['32', 'x'],
                                    ['32', '1.5'], ['32', '32', '32'], ['4097', '32']])
def test_cli_refuses_bad_sizes_with_exit_2(values, tmp_path, capsys):
    """Two ints 1..4096 or a one-line argparse error, exit 2, before any training."""
    out = tmp_path / 'ck.npz'
    with pytest.raises(SystemExit) as exc:
        train_main(['--rl-steps', '10', '--rl-critic-hidden', *values, '--output', str(out)])
    assert exc.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines()
           if line.startswith('train: error')]
    assert len(err) == 1 and '--rl-critic-hidden' in err[0]
    assert not out.exists()


def test_cli_option_reaches_the_checkpoint_metadata(tmp_path):
    """The sizes are stored in meta['rl']['config']['agent'] and the command line."""
    out = tmp_path / 'ck.npz'
    assert train_main(SHORT_TRAIN + ['--rl-critic-hidden', '48', '40',
                                     '--output', str(out)]) == 0
    weights, meta = load_checkpoint(str(out))
    assert meta['rl']['config']['agent']['critic_hidden'] == [48, 40]
    assert '--rl-critic-hidden 48 40' in meta['command']
    assert weights.hidden == (32, 64) and weights.obs_dim == OBS_DIM
