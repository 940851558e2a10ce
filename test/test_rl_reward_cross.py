"""The joint-coupling term of the closed-loop reward (RLReward.cross, --rl-reward-cross)."""

from dataclasses import replace

from nnftsmc_ros.learning.compensator import ActorWeights, load_checkpoint
from nnftsmc_ros.learning.rl import (check_cross, closed_loop_reward, quick_rl_config, RLReward,
                                     train_rl)
from nnftsmc_ros.learning.training import TrainConfig
from nnftsmc_ros.tools.train import build_parser, main as train_main, rl_config_from_args
import numpy as np
import pytest
from rl_test_utils import SHORT_TRAIN

pytestmark = pytest.mark.unit


def _old_reward(e1, e2, u, u_prev, w):
    """Return the reward without the coupling term, written out (the formula before it)."""
    x1, x2 = np.asarray(e1) / w.e1_scale, np.asarray(e2) / w.e2_scale
    h1, h2 = np.sqrt(1.0 + x1 ** 2) - 1.0, np.sqrt(1.0 + x2 ** 2) - 1.0
    du = (np.asarray(u) - np.asarray(u_prev)) / w.du_scale
    over = np.maximum(np.abs(u) - w.u_bound, 0.0)
    return -w.scale * (w.e1 * h1 + w.e2 * h2 + w.du * du ** 2 + w.effort * over ** 2)


def test_cross_term_by_hand():
    """r_j = -c (own_j + x_j own_k), own = w_e1 h(e1/s1) + w_e2 h(e2/s2), k the other joint."""
    w = RLReward(e1=1.0, e1_scale=0.01, e2=0.1, e2_scale=0.1, du=0.5, du_scale=0.01,
                 effort=10.0, u_bound=0.9, form='square', scale=0.1, cross=(0.5, 2.0))
    e1 = np.array([[0.02, 0.01]])  # rad -> x1 = 2, 1 -> h = 4, 1
    e2 = np.array([[0.3, 0.1]])    # rad/s -> x2 = 3, 1 -> 0.1 h = 0.9, 0.1
    u = np.array([[0.95, 0.0]])    # joint 1: over the bound by 0.05 -> 10 * 0.0025
    u_prev = np.array([[0.93, 0.0]])  # joint 1: du = 0.02 -> 0.5 * 4
    r = closed_loop_reward(e1, e2, u, u_prev, w)
    own1, own2 = 4.0 + 0.9, 1.0 + 0.1
    assert r.shape == (1, 2)
    assert r[0, 0] == pytest.approx(-0.1 * (own1 + 2.0 + 0.025 + 0.5 * own2))
    assert r[0, 1] == pytest.approx(-0.1 * (own2 + 2.0 * own1))
    # One weight: both joints; pseudo-Huber h as the own terms.
    hub = closed_loop_reward(np.array([0.02, 0.0]), np.zeros(2), np.zeros(2), np.zeros(2),
                             replace(w, form='huber', cross=1.5))
    h = np.sqrt(5.0) - 1.0
    assert hub == pytest.approx([-0.1 * h, -0.1 * 1.5 * h])
    # (x, 0): only joint 1 pays for joint 2's error.
    one_way = closed_loop_reward(np.array([0.01, 0.02]), np.zeros(2), np.zeros(2), np.zeros(2),
                                 replace(w, cross=(1.0, 0.0)))
    assert one_way == pytest.approx([-0.1 * (1.0 + 4.0), -0.1 * 4.0])
    with pytest.raises(ValueError, match='2 joints'):
        closed_loop_reward(0.02, 0.3, 0.0, 0.0, replace(w, cross=0.5))


def test_zero_cross_is_the_old_reward_bit_for_bit():
    """A cross weight 0 (the default) or (0, 0) gives the reward without the term exactly."""
    rng = np.random.default_rng(3)
    e1, e2 = rng.normal(0, 0.05, (64, 2)), rng.normal(0, 0.5, (64, 2))
    u, u_prev = rng.uniform(-1, 1, (64, 2)), rng.uniform(-1, 1, (64, 2))
    w = RLReward()
    old = _old_reward(e1, e2, u, u_prev, w)
    assert w.cross == 0.0
    assert np.array_equal(closed_loop_reward(e1, e2, u, u_prev, w), old)
    assert np.array_equal(closed_loop_reward(e1, e2, u, u_prev, replace(w, cross=(0.0, 0.0))),
                          old)
    assert not np.array_equal(closed_loop_reward(e1, e2, u, u_prev, replace(w, cross=0.5)),
                              old)


def test_check_cross():
    """One weight: both joints; two: per joint; NaN, inf, negative and 3 weights refused."""
    assert check_cross(0.5) == [0.5, 0.5]
    assert check_cross((0.5, 0.0)) == [0.5, 0.0]
    for bad, why in ((float('nan'), 'finite'), (-1.0, '>= 0'), ((0.1, float('inf')), 'finite'),
                     ((0.1, 0.2, 0.3), '1 weight or 2')):
        with pytest.raises(ValueError, match=why):
            check_cross(bad)


def test_cross_in_the_rl_stage():
    """Zero cross leaves the stage's weights unchanged; a weight changes them; bad refused."""
    cfg = quick_rl_config(steps=120, critic_warmup=10, validate_every=0, validation_arms=2,
                          validation_s=0.05, base=replace(TrainConfig(), n_envs=4))
    start = ActorWeights.random(seed=2)

    def final_actor(result, j=0):
        """Return the trained (not the selected) actor of joint j as one vector."""
        return np.concatenate([np.ravel(x) for layer in result.agents[j].actor_arrays()
                               for x in layer])

    base = train_rl(cfg, start=start)
    zero = train_rl(replace(cfg, reward=replace(cfg.reward, cross=(0.0, 0.0))), start=start)
    assert np.array_equal(base.weights.to_flat()[0], zero.weights.to_flat()[0])
    assert all(np.array_equal(final_actor(base, j), final_actor(zero, j)) for j in range(2))
    cross = train_rl(replace(cfg, reward=replace(cfg.reward, cross=(2.0, 0.0))), start=start)
    assert not np.array_equal(final_actor(base), final_actor(cross))
    with pytest.raises(ValueError, match='cross'):
        train_rl(replace(cfg, reward=replace(cfg.reward, cross=-1.0)), start=start)


def test_cli_option_reaches_the_rl_config(tmp_path):
    """--rl-reward-cross: one weight or a pair in RLConfig.reward.cross and the metadata."""
    p = build_parser()
    assert rl_config_from_args(p.parse_args([]), TrainConfig()).reward.cross == 0.0
    one = rl_config_from_args(p.parse_args(['--rl-reward-cross', '0.5']), TrainConfig())
    assert one.reward.cross == 0.5
    pair = rl_config_from_args(p.parse_args(['--rl-reward-cross', '2', '0']), TrainConfig())
    assert pair.reward.cross == (2.0, 0.0)
    out = tmp_path / 'ck.npz'
    assert train_main(SHORT_TRAIN + ['--rl-reward-cross', '0.5', '0',
                                     '--output', str(out)]) == 0
    _, meta = load_checkpoint(str(out))
    assert meta['rl']['config']['reward']['cross'] == [0.5, 0.0]


@pytest.mark.parametrize('bad', [['nan'], ['-1'], ['inf'], ['x'], ['0.1', '0.2', '0.3']])
def test_cli_refuses_bad_cross(bad, capsys, tmp_path):
    """NaN, negative, inf, non-numbers and 3 weights: one error line, exit 2, no training."""
    with pytest.raises(SystemExit) as exit_:
        train_main(['--rl-steps', '200', '--rl-reward-cross', *bad,
                    '--output', str(tmp_path / 'ck.npz')])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('train: error: argument --rl-reward-cross')
    assert not (tmp_path / 'ck.npz').exists()
