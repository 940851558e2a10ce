"""
Training the DDPG compensator for n joints (issue 22): 2, 6 and 7 joints, checkpoints per arm.

Small configurations (a few arms, a few hundred ticks): the point is that the n-joint path
runs, gives one finite actor per joint that a Compensator of that arm accepts and the law runs
with, that a checkpoint of one arm is refused by another with one line, and that the paper
arm's path is the one it was (same environment class, same weights as the code before issue
22: ``test_paper_arm_short_run_matches_the_code_before_issue_22``).
"""

from dataclasses import replace
import hashlib
import json
import os
from pathlib import Path
import subprocess
import sys

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.urdf_model import UrdfModel
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning import numerics
from nnftsmc_ros.learning.compensator import (checkpoint_robot, default_checkpoint_path,
                                              load_checkpoint, load_compensator,
                                              save_checkpoint, WeightError)
from nnftsmc_ros.learning.training import (make_env, quick_config, robot_config,
                                           robot_design, train, TrainConfig,
                                           VecArms, VecRobotArms)
import numpy as np
import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / 'config' / 'scenarios'


def tiny(robot=None, **changes):
    """Return a tiny configuration (4 arms, 80 + 20 ticks, batch 32, no validation)."""
    base = quick_config(n_envs=4, warm_steps=80, ddpg_steps=20, critic_warmup=5,
                        batch_size=32, buffer_size=2000, validate_every=0, **changes)
    return base if robot is None else _with_groups(robot_config(base, robot))


def _with_groups(config):
    """Return ``config`` with two payload groups (fewer true models to build)."""
    return replace(config, robot_ranges=replace(config.robot_ranges, payload_groups=2))


@pytest.mark.parametrize('robot, joints', [(None, 2), ('ur5', 6), ('panda', 7)])
def test_training_runs_for_n_joints_and_its_actors_drive_the_arm(robot, joints, tmp_path):
    """2, 6, 7 joints: n finite actors; saved, loaded for that arm, the law runs finite."""
    result = train(tiny(robot))
    w = result.weights
    assert w.n_joints == joints and len(result.agents) == joints
    flat, _ = w.to_flat()
    assert np.all(np.isfinite(flat))
    assert result.transitions == 100 * 4 * joints
    name = robot or 'paper_arm'
    path = tmp_path / f'ddpg_compensator_{name}.npz'
    save_checkpoint(str(path), w, {'robot': name})
    scenario = load_scenario(str(SCENARIOS / f'{robot or "paper"}_default.yaml'))
    comp = load_compensator(str(path), robot=name)
    law = build_law(scenario, 'ddpg_nnftsmc', compensator=comp)
    m = run_episode(scenario, law, steps=200).metrics()
    assert m['diverged_at'] is None
    assert len(m['rms_position']) == joints
    assert np.all(np.isfinite(m['rms_position'])) and np.all(np.isfinite(m['torque_tv_per_s']))
    assert np.any(np.abs(law.compensation) > 0.0)  # the actors act


def test_robot_training_is_seeded():
    """The same URDF-arm configuration gives the same weights twice, another seed others."""
    a = train(tiny('ur5')).weights.to_flat()[0]
    b = train(tiny('ur5')).weights.to_flat()[0]
    c = train(tiny('ur5', seed=1)).weights.to_flat()[0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_urdf_arm_design_is_per_joint():
    """a_max, kv and the d_hat scale have one entry per joint, from the model (the rule)."""
    model = UrdfModel.load('panda')
    config = robot_config(TrainConfig(), 'panda')
    design, scale = robot_design(model, config.robot_design, config.design)
    assert len(design.a_max) == len(design.kv) == 7 and scale.shape == (7, 5)
    rule = config.robot_design  # a_max_j = min(cap_j, max(effort_j, a_min))
    assert np.allclose(design.a_max, np.minimum(rule.a_max_cap,
                                                np.maximum(model.effort_limit, 50.0)))
    assert np.allclose(scale[:, 3], np.asarray(design.a_max) / 8.0)
    assert design.lambda_small == (400.0,) * 5 + (100.0, 400.0)
    # kv_j = c_j max(kv_min, kv_inertia m_j)
    assert np.all(np.asarray(design.kv) >= rule.kv_min * np.asarray(rule.kv_scale) - 1e-12)


def test_urdf_arm_references_stay_in_range_and_under_the_speed_cap():
    """The randomised references keep every joint inside its limits and its speed cap."""
    config = _with_groups(robot_config(quick_config(n_envs=16), 'panda'))
    env = make_env(config, 16, seed=3)
    assert isinstance(env, VecRobotArms)
    env.reset()
    model = env.model
    t = np.arange(0.0, 3.0, 0.01)
    q = np.array([env.reference(x)[0] for x in t])
    dq = np.array([env.reference(x)[1] for x in t])
    assert np.all(q >= model.position_lower - 1e-9) and np.all(q <= model.position_upper + 1e-9)
    assert np.all(np.abs(dq) <= config.robot_ranges.speed[1] * model.velocity_limit + 1e-9)


def test_paper_arm_default_config_is_the_two_joint_fast_path():
    """TrainConfig() trains the paper arm on VecArms (closed form), as before issue 22."""
    assert TrainConfig().robot is None
    assert type(make_env(TrainConfig(), 4, seed=0)) is VecArms


def test_a_checkpoint_of_another_arm_is_refused_in_one_line(tmp_path):
    """Panda's actors into UR5: one line naming both; the paper's into Panda's law too."""
    w = train(tiny('panda')).weights
    path = tmp_path / 'ddpg_compensator_panda.npz'
    save_checkpoint(str(path), w, {'robot': 'panda'})
    with pytest.raises(WeightError) as info:
        load_compensator(str(path), robot='ur5')
    text = str(info.value)
    assert '\n' not in text and 'panda (7 joints)' in text and 'not ur5' in text
    scenario = load_scenario(str(SCENARIOS / 'panda_default.yaml'))
    paper = load_compensator(default_checkpoint_path())
    with pytest.raises(ValueError) as info:
        build_law(scenario, 'ddpg_nnftsmc', compensator=paper)
    assert '\n' not in str(info.value) and '2 actors' in str(info.value)
    _, meta = load_checkpoint(default_checkpoint_path())
    assert checkpoint_robot(meta) == 'paper_arm'


def test_default_checkpoint_path_per_robot():
    """None / paper_arm: the paper file; a name: its file or None; no path escapes."""
    paper = default_checkpoint_path()
    assert paper is not None and os.path.basename(paper) == 'ddpg_compensator.npz'
    assert default_checkpoint_path('paper_arm') == paper
    assert default_checkpoint_path('no_such_arm') is None
    assert default_checkpoint_path('../checkpoints/ddpg_compensator') is None
    for robot in ('ur5', 'panda'):
        path = default_checkpoint_path(robot)
        if path is not None:  # shipped with issue 22
            assert os.path.basename(path) == f'ddpg_compensator_{robot}.npz'
            weights, meta = load_checkpoint(path)
            assert meta['robot'] == robot
            assert weights.n_joints == UrdfModel.load(robot).n


def test_save_checkpoint_is_byte_reproducible(tmp_path):
    """The same weights and metadata give the same bytes (no time stamp in the archive)."""
    w = train(tiny()).weights
    a, b = tmp_path / 'a.npz', tmp_path / 'b.npz'
    save_checkpoint(str(a), w, {'robot': 'paper_arm'})
    save_checkpoint(str(b), w, {'robot': 'paper_arm'})
    assert a.read_bytes() == b.read_bytes()
    w2, meta = load_checkpoint(str(a))
    assert np.array_equal(w2.to_flat()[0], w.to_flat()[0]) and meta == {'robot': 'paper_arm'}


def _train_cli(*args, cwd=REPO):
    env = {k: v for k, v in os.environ.items() if k not in numerics.PINNED_ENV}
    return subprocess.run([sys.executable, '-m', 'nnftsmc_ros.tools.train', *args],
                          cwd=str(cwd), env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize('args, message', [
    (['--robot', 'ur5', '--scenario', 'config/scenarios/panda_default.yaml'],
     '--robot ur5, but the scenario is for panda'),
    (['--robot', 'panda', '--scenario', 'config/scenarios/paper_default.yaml'],
     '--robot panda, but the scenario is for the paper arm'),
    (['--robot', 'panda', '--rl-steps', '10', '--rl-central-critic'],
     'the centralised critic (--rl-central-critic) is two-joint'),
])
def test_train_cli_refuses_a_mismatched_robot_in_one_line(args, message, tmp_path):
    """A --robot that is not the scenario's, or the two-joint central critic on an arm: 1 line."""
    result = _train_cli(*args, '--output', str(tmp_path / 'x.npz'))
    assert result.returncode != 0
    assert message in result.stderr and not (tmp_path / 'x.npz').exists()


#: sha256 of the weights of ``train`` with :data:`SHORT` (pinned numerics) measured with the
#: code before issue 22 (commit 7e83551) and with this code: the paper arm's path kept.
PAPER_SHORT_DIGEST = 'c332e0b7485ce78cf35420fbcabd6909252b7450033c5ab2bc8f7de27b551079'
SHORT = ['--n-envs', '8', '--warm-steps', '300', '--ddpg-steps', '100', '--critic-warmup',
         '20', '--validate-every', '0', '--no-eval', '--quiet']


@pytest.mark.processes
def test_paper_arm_short_run_matches_the_code_before_issue_22(tmp_path):
    """A short paper-arm ``train`` gives the weights the pre-issue-22 code gave, bit for bit."""
    path = tmp_path / 'paper.npz'
    result = _train_cli(*SHORT, '--output', str(path))
    assert result.returncode == 0, result.stderr[-2000:]
    with np.load(path) as f:
        digest = hashlib.sha256(f['data'].tobytes()).hexdigest()
        meta = json.loads(str(f['metadata']))
    assert meta['numerics']['pinned'] is True
    assert 'robot' not in meta
    assert digest == PAPER_SHORT_DIGEST
