"""The closed-loop RL stage on n joints: the coupling term by hand, pure RL on Panda (7 joints)."""

from dataclasses import replace

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (Compensator, default_checkpoint_path,
                                              load_checkpoint)
from nnftsmc_ros.learning.rl import (check_bc_end, check_cross, closed_loop_reward,
                                     curriculum_ranges, effort_bound, other_joints,
                                     quick_rl_config, RLReward, stage_env, train_rl)
from nnftsmc_ros.learning.training import robot_config, TrainConfig
from nnftsmc_ros.package_files import find_shipped_file
from nnftsmc_ros.tools import rl_curves
from nnftsmc_ros.tools.rl_eval import main as rl_eval_main, pure_rl_goal
from nnftsmc_ros.tools.train import main as train_main
import numpy as np
import pytest

pytestmark = pytest.mark.unit

#: Pure RL on Panda, as short as it runs: 8 arms, 60 ticks, no warm start, no expert.
PURE_PANDA = ['--robot', 'panda', '--warm-steps', '0', '--ddpg-steps', '0', '--n-envs', '8',
              '--rl-steps', '60', '--rl-final-init', '3e-3', '--rl-bc-start', '0',
              '--rl-bc-end', '0', '--rl-critic-warmup', '4', '--rl-validate-every', '20',
              '--rl-validation-arms', '2', '--rl-validation-s', '0.01', '--no-eval', '--quiet']


def test_coupling_term_on_three_joints_by_hand():
    """
    Joint j pays c x_j times the mean of the other joints' error terms (square form).

    e1' = (0.01, 0.02, 0.03) rad, e2' = 0, u = u_prev: own terms (1, 4, 9) (scales 0.01 rad);
    x = (1, 0, 2): r = -0.1 (1 + (4 + 9) / 2, 4, 9 + 2 (1 + 4) / 2).
    """
    w = RLReward(form='square', cross=(1.0, 0.0, 2.0))
    e1 = np.array([[0.01, 0.02, 0.03]])
    zero = np.zeros((1, 3))
    r = closed_loop_reward(e1, zero, zero, zero, w)
    assert r == pytest.approx(-0.1 * np.array([[1.0 + 6.5, 4.0, 9.0 + 5.0]]))
    one = closed_loop_reward(e1, zero, zero, zero, replace(w, cross=0.5))
    assert one == pytest.approx(-0.1 * np.array([[1.0 + 3.25, 4.0 + 2.5, 9.0 + 1.25]]))
    assert np.array_equal(closed_loop_reward(e1, zero, zero, zero, replace(w, cross=0.0)),
                          -0.1 * np.array([[1.0, 4.0, 9.0]]))
    # Two joints: the other joint's value exactly, as before the n-joint port.
    own = np.random.default_rng(0).normal(size=(16, 2))
    assert np.array_equal(other_joints(own), own[..., ::-1])
    with pytest.raises(ValueError, match='1 weight or 3'):
        closed_loop_reward(e1, zero, zero, zero, replace(w, cross=(1.0, 0.0)))
    assert check_cross(0.5, 7) == [0.5] * 7
    assert check_bc_end((0.1,) * 7, 7) == [0.1] * 7
    with pytest.raises(ValueError, match=r'1 floor or 7 \(one per joint\), got 2'):
        check_bc_end((0.1, 0.2), 7)


def test_urdf_curriculum_and_effort_bound_are_in_the_arm_terms():
    """
    A URDF arm's curriculum moves RobotRanges' initial error and payload share.

    RLReward.clamp_bound: Panda's wrists apply 12 of a_max 50 N m, so their |u| bound is
    0.9 x 12 / 50; the other joints (87 of 87 N m) keep 0.9; off: the one bound.
    """
    cfg = quick_rl_config(base=robot_config(TrainConfig(), 'panda'), initial_error=(0.1, 0.3),
                          robot_payload=((0.0, 0.4), (0.0, 1.0)), curriculum=0.5)
    mid = curriculum_ranges(cfg, 0.25)
    assert type(mid).__name__ == 'RobotRanges'
    assert mid.initial_error == pytest.approx(0.2) and mid.payload == pytest.approx((0.0, 0.7))
    assert curriculum_ranges(cfg, 1.0).payload == pytest.approx((0.0, 1.0))
    env = stage_env(replace(cfg, base=replace(cfg.base, n_envs=2)), 2, 0, 0.0)
    env.reset()
    bound = effort_bound(env, RLReward(clamp_bound=True))
    assert bound == pytest.approx([0.9] * 4 + [0.9 * 12.0 / 50.0] * 3)
    assert effort_bound(env, RLReward()) is None
    u = np.full((1, 7), 0.5)
    zero = np.zeros((1, 7))
    r = closed_loop_reward(zero, zero, u, u, RLReward(clamp_bound=True), bound)
    assert r[0] == pytest.approx([0.0] * 4 + [-0.1 * 10.0 * (0.5 - 0.216) ** 2] * 3)


def test_pure_rl_on_panda_runs_and_round_trips_into_seven_actors(tmp_path, capsys):
    """
    Pure RL on 7 joints: train --robot panda --warm-steps 0 --ddpg-steps 0 --rl-steps N.

    Rewards and validations are finite, the stage starts from untrained actors, the stage's
    wall times go beside the checkpoint (``.timing.json``), the kept actors load into a
    Compensator of 7 actors that the law runs; the centralised critic is refused in one line
    (two-joint).
    """
    out = tmp_path / 'pure.npz'
    assert train_main(PURE_PANDA + ['--output', str(out)]) == 0
    weights, meta = load_checkpoint(str(out))
    assert meta['robot'] == 'panda' and meta['rl']['start'] == 'untrained'
    assert meta['rl']['env_ticks'] == 60 and meta['rl']['updates'] > 4
    rows = [e for e in meta['rl']['log'] if 'validation' in e]
    assert len(rows) >= 2
    rewards = [e['reward'] for e in rows[1:]]
    assert all(np.isfinite(r) and r <= 0.0 for r in rewards)
    assert all(len(e['validation']['E_s']) == 7 and np.all(np.isfinite(e['validation']['E_s']))
               for e in rows)
    assert len(weights.layers) == 7
    # No clock in the checkpoint (the same command, the same file); rl_curves reads it back.
    assert 'wall_s' not in meta['rl'] and all('wall_s' not in e for e in meta['rl']['log'])
    walls = [e['wall_s'] for e in rl_curves.load_run(str(out))['rl']['log'] if 'validation' in e]
    assert len(walls) == len(rows) and walls == sorted(walls)
    with pytest.raises(SystemExit):
        rl_curves.main(['--joint', '8', str(out), '--output', str(tmp_path / 'c.png')])
    assert 'has 7 joints, not 8' in capsys.readouterr().err
    scenario = load_scenario(find_shipped_file('config', 'scenarios', 'panda_default.yaml'))
    law = build_law(scenario, 'ddpg_nnftsmc')
    comp = Compensator(weights, law.nominal, scenario.dt)
    law.set_compensator(comp)
    assert comp.n_joints == 7
    m = run_episode(scenario, law, steps=20).metrics()
    assert m['diverged_at'] is None and np.all(np.isfinite(m['rms_position']))
    with pytest.raises(SystemExit) as exit_:
        train_main(PURE_PANDA + ['--rl-central-critic', '--output', str(tmp_path / 'c.npz')])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith('train: error: argument --rl-central-critic') and '7' in err
    cfg = quick_rl_config(base=robot_config(TrainConfig(), 'panda'))
    with pytest.raises(ValueError, match='two-joint'):
        train_rl(replace(cfg, agent=cfg.agent._replace(central_critic=True)))


def test_rl_eval_pure_goal_against_the_shipped_checkpoint(capsys):
    """
    rl_eval's pure-RL goal: the median of the runs' mean E_s over the shipped checkpoint's.

    The shipped checkpoint given as the one run is 1.0x of itself (met); a = 0 is the law
    without a compensator (another number); --pure without --robot is one error line.
    """
    shipped = default_checkpoint_path('panda')
    goal = pure_rl_goal('panda', [shipped], steps=100)
    assert goal['ratio'] == 1.0 and goal['met'] and goal['median'] == goal['shipped']
    assert np.isfinite(goal['a_zero']) and goal['a_zero'] != goal['shipped']
    assert len(goal['per_joint']['None']) == 7
    with pytest.raises(SystemExit) as exit_:
        rl_eval_main(['--pure', shipped])
    assert exit_.value.code == 2
    assert '--pure and --robot go together' in capsys.readouterr().err
