"""The RL stage's per-limit bound (RLConfig.a_max_per_limit, train --rl-a-max-per-limit)."""

from dataclasses import fields, replace

from nnftsmc_ros.learning.compensator import load_checkpoint
from nnftsmc_ros.learning.rl import (check_a_max_per_limit, limit_bounds, quick_rl_config,
                                     RLConfig, stage_env)
from nnftsmc_ros.learning.training import robot_config, TrainConfig
from nnftsmc_ros.tools.train import main as train_main, rl_config_to_dict
import numpy as np
import pytest

pytestmark = pytest.mark.unit

#: Panda's effort limits (N m) and its recipe's a_max (joints 1, 3 capped at 70 N m since its
#: ddpg_nnftsmc sends the 'allocate' output stage's torque; 40 N m before).
PANDA_LIMIT = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
PANDA_A_MAX = np.array([70.0, 87.0, 70.0, 87.0, 50.0, 50.0, 50.0])


def _panda(**changes):
    return quick_rl_config(base=replace(robot_config(TrainConfig(), 'panda'), n_envs=2),
                           **changes)


def _model(cfg):
    from nnftsmc_ros.arm.urdf_model import UrdfModel
    return UrdfModel.load(cfg.base.robot)


def test_bound_and_noise_per_joint_in_the_joints_terms():
    """
    K = 1: the wrists' a_max 50 -> 12 N m (their effort limit), the other joints as the recipe.

    The d_hat feature scale follows a_max (a_max / 8), and a normalised action u moves the
    applied torque by u a_max_j: the exploration noise sigma (normalised) is sigma a_max_j N m
    per joint (1.2 N m on the wrists at sigma 0.1, where it was 5 N m).  K = 0.5: every joint
    at most half its limit (joints 1-4: 43.5 N m, the wrists 6 N m).  Off: the recipe's a_max.
    """
    off = _panda()
    model = _model(off)
    assert limit_bounds(off, model) is off
    env0 = stage_env(off, 2, 0, 0.0, model)
    assert env0.a_max == pytest.approx(PANDA_A_MAX)
    cfg = limit_bounds(_panda(a_max_per_limit=1.0), model)
    env1 = stage_env(cfg, 2, 0, 0.0, model)
    assert env1.a_max == pytest.approx(np.minimum(PANDA_A_MAX, PANDA_LIMIT))
    assert env1.scale[:, 3] == pytest.approx(env1.a_max / 8.0)
    assert env1.scale[:, [0, 1, 2, 4]] == pytest.approx(env0.scale[:, [0, 1, 2, 4]])
    half = stage_env(limit_bounds(_panda(a_max_per_limit=0.5), model), 2, 0, 0.0, model)
    assert half.a_max == pytest.approx([43.5, 43.5, 43.5, 43.5, 6.0, 6.0, 6.0])
    # The torque a normalised action applies, per joint: u a_max_j (below every clamp here).
    taus = []
    for u in (0.0, 0.1):
        env = stage_env(cfg, 2, 0, 0.0, model)
        env.reset()
        env.step(np.full((2, 7), u))
        taus.append(env.tau_prev.copy())
    assert np.all(np.abs(taus[1]) < PANDA_LIMIT)
    assert taus[1] - taus[0] == pytest.approx(np.broadcast_to(0.1 * env1.a_max, (2, 7)),
                                              abs=1e-9)


def test_validation_refuses_in_one_line():
    """K must be a finite number > 0, and only on a URDF arm (its effort limits)."""
    assert check_a_max_per_limit(None) is None
    assert check_a_max_per_limit(0.5) == 0.5
    for bad in (0.0, -1.0, float('nan'), float('inf'), 'x'):
        with pytest.raises(ValueError, match='a_max_per_limit must be'):
            check_a_max_per_limit(bad)
    with pytest.raises(ValueError, match='is for a URDF arm'):
        check_a_max_per_limit(1.0, urdf=False)
    with pytest.raises(ValueError, match='is for a URDF arm'):
        limit_bounds(quick_rl_config(a_max_per_limit=1.0), None)


def test_cli_refuses_before_any_training(capsys):
    """The train CLI exits 2 with one error line for a bad K or K on the paper arm."""
    for argv in (['--rl-steps', '10', '--rl-a-max-per-limit', '1'],
                 ['--robot', 'panda', '--rl-steps', '10', '--rl-a-max-per-limit', '0']):
        with pytest.raises(SystemExit) as exc:
            train_main(argv + ['--output', 'unused.npz'])
        assert exc.value.code == 2
        errors = [line for line in capsys.readouterr().err.splitlines() if 'error:' in line]
        assert len(errors) == 1 and 'argument --rl-a-max-per-limit: ' in errors[0]


def test_default_leaves_the_rl_metadata_as_before():
    """Off (the default), the RL config's metadata has exactly the keys it had before."""
    before = [f.name for f in fields(RLConfig) if f.name != 'a_max_per_limit']
    out = rl_config_to_dict(RLConfig())
    assert list(out) == before and out['base'] is None
    assert RLConfig().a_max_per_limit is None
    assert rl_config_to_dict(RLConfig(a_max_per_limit=1.0))['a_max_per_limit'] == 1.0


def test_pure_rl_checkpoint_carries_the_bound(tmp_path):
    """A short pure-RL train with K = 1: the checkpoint's a_max (what the law deploys) and K."""
    out = tmp_path / 'k1.npz'
    argv = ['--robot', 'panda', '--warm-steps', '0', '--ddpg-steps', '0', '--n-envs', '8',
            '--rl-steps', '40', '--rl-final-init', '3e-3', '--rl-bc-start', '0',
            '--rl-bc-end', '0', '--rl-critic-warmup', '4', '--rl-validate-every', '20',
            '--rl-validation-arms', '2', '--rl-validation-s', '0.01', '--no-eval', '--quiet',
            '--rl-a-max-per-limit', '1', '--output', str(out)]
    assert train_main(argv) == 0
    weights, meta = load_checkpoint(str(out))
    assert np.asarray(weights.a_max) == pytest.approx(np.minimum(PANDA_A_MAX, PANDA_LIMIT))
    assert meta['rl']['config']['a_max_per_limit'] == 1.0
