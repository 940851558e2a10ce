"""
The expert's per-joint reaching slope and compensation cap (issue 22, accuracy, fourth pass).

On Panda and UR5 the expert's E_s on the default scenario is 92-100 % the first 0.1 s: the
arm starts at rest on a reference that moves (dq_d(0) = A w), and the strong joints' reaching
effort in that transient throws the weak wrist (12 N m on Panda, 28 N m on UR5) past its
clamp through the coupled axes (Panda's coaxial joints 1 and 3 at q0, UR5's parallel axes 2,
3, 4).  The recipes cap a_max on those joints (``RobotDesignRule.a_max_cap``) and give Panda's
joint 6 its own lambda_small (``CompensatorDesign.lambda_small`` per joint), which the prior
rows, the numpy and torch actors and the tick carry (doc/n_joints_training.md, "The start-up
transient").
"""

from pathlib import Path

from nnftsmc_ros.arm.dynamics import ARRAY_OPS
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.urdf_model import UrdfModel
from nnftsmc_ros.control.gain_sweep import tracking
from nnftsmc_ros.learning.arm_design import arm_design
from nnftsmc_ros.learning.compensator import (ActorWeights, CompensatorDesign, load_checkpoint,
                                              NumpyActors, OBS_DIM, prior_rows,
                                              reaching_velocity)
from nnftsmc_ros.learning.training import (robot_config, robot_design, ROBOT_RECIPES,
                                           RobotDesignRule, TrainConfig)
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
SLOPES = (400.0, 400.0, 400.0, 400.0, 400.0, 100.0, 400.0)


def test_a_per_joint_lambda_small_is_taken_per_column_and_a_scalar_one_is_unchanged():
    """e2_ref of column j uses lambda_small_j; one slope gives the formula as before."""
    e1 = np.random.default_rng(0).normal(0.0, 0.02, (20, 7))
    d = CompensatorDesign(lambda_small=SLOPES)
    assert d.lambda_small == SLOPES
    got = reaching_velocity(e1, d, ARRAY_OPS)
    for j, ls in enumerate(SLOPES):
        one = reaching_velocity(e1[:, j], CompensatorDesign(lambda_small=ls), ARRAY_OPS)
        assert np.array_equal(got[:, j], one)
    scalar = CompensatorDesign(lambda_small=25.0)
    want = -(1.5 * e1 + (25.0 - 1.5) * 0.01 * np.tanh(e1 / 0.01))
    assert np.array_equal(reaching_velocity(e1, scalar, ARRAY_OPS), want)
    assert isinstance(CompensatorDesign().lambda_small, float)


def test_the_design_round_trips_and_its_prior_rows_hold_one_slope_per_joint():
    """to_dict / from_dict keep the tuple; prior_rows and arm_design carry it per joint."""
    d = CompensatorDesign(a_max=(50.0,) * 7, kv=(10.0,) * 7, lambda_small=SLOPES, prior=True)
    assert CompensatorDesign.from_dict(d.to_dict()) == d
    assert CompensatorDesign.from_dict(CompensatorDesign().to_dict()) == CompensatorDesign()
    rows = prior_rows(d, 7)
    assert rows[:, 1].tolist() == list(SLOPES) and np.all(rows[:, 2:] == [1.5, 0.01, 1.0])
    w = ActorWeights.random(d, seed=1, n_joints=7)
    w = ActorWeights(w.layers, np.tile(d.feature_scale, (7, 1)), w.a_max, prior=rows)
    assert arm_design(7, 'panda', w).lambda_small == SLOPES
    same = ActorWeights(w.layers, w.feature_scale, w.a_max, prior=prior_rows(
        CompensatorDesign(a_max=(50.0,) * 7, kv=(10.0,) * 7, lambda_small=400.0), 7))
    assert arm_design(7, 'panda', same).lambda_small == 400.0


def test_the_folded_tick_prior_uses_each_joints_slope():
    """The numpy actors' one-product prior (the tick's, the kernel's fold) = a* / a_max."""
    d = CompensatorDesign(a_max=(40.0, 87.0, 40.0, 87.0, 50.0, 50.0, 50.0), kv=(12.0,) * 7,
                          lambda_small=SLOPES, prior=True)
    w = ActorWeights.random(d, seed=2, n_joints=7)
    w = ActorWeights(w.layers, np.tile(d.feature_scale, (7, 1)), w.a_max, prior=prior_rows(d, 7))
    raw = np.random.default_rng(3).normal(0.0, 0.02, (30, 7, OBS_DIM)) * [1, 5, 1, 500, 1]
    z = NumpyActors(w).prior_logit(raw.reshape(30, -1))
    e1, e2, dh = raw[..., 0], raw[..., 1], raw[..., 3]
    want = (dh - 12.0 * (e2 - reaching_velocity(e1, d, ARRAY_OPS))) / np.asarray(d.a_max)
    assert np.allclose(z, want, rtol=1e-12, atol=1e-12)
    slow = (e2 - reaching_velocity(e1, CompensatorDesign(), ARRAY_OPS))[:, 5]
    assert not np.allclose(want[:, 5], (dh[:, 5] - 12.0 * slow) / 50.0)  # joint 6's 100 acts


def test_a_max_cap_bounds_the_rule_and_needs_one_bound_per_joint():
    """a_max_j = min(cap_j, max(effort_j, a_min)); a cap of another length is one line."""
    model = UrdfModel.load('panda')
    cap = (40.0, np.inf, 40.0, np.inf, np.inf, np.inf, np.inf)
    d = robot_design(model, RobotDesignRule(a_max_cap=cap))[0]
    assert d.a_max == (40.0, 87.0, 40.0, 87.0, 50.0, 50.0, 50.0)
    with pytest.raises(ValueError, match=r'^a_max_cap: expected one bound per joint \(7\), '
                                         r'got 6$'):
        robot_design(model, RobotDesignRule(a_max_cap=cap[:6]))


@pytest.mark.parametrize('arm', ['panda', 'ur5'])
def test_the_shipped_checkpoint_carries_the_recipes_design(arm):
    """The shipped actors' prior rows and a_max are the recipe's (kv, lambda_small, cap)."""
    w, meta = load_checkpoint(str(ROOT / 'checkpoints' / f'ddpg_compensator_{arm}.npz'))
    config = robot_config(TrainConfig(), arm, prior=True)
    d = robot_design(UrdfModel.load(arm), config.robot_design, config.design)[0]
    assert np.array_equal(w.a_max, d.a_max)
    assert np.array_equal(w.prior, prior_rows(d, len(d.a_max)))
    recipe = ROBOT_RECIPES[arm]
    assert np.all(w.prior[:, 1] == np.broadcast_to(recipe['lambda_small'], len(d.a_max)))
    assert meta['command'] == f'train --robot {arm} --seed 0 --output ddpg_compensator_{arm}.npz'


def _rated_corner(arm, tmp_path):
    """Return the arm's default scenario with the rated payload, its centre 6 cm off per axis."""
    data = yaml.safe_load(open(ROOT / 'config' / 'scenarios' / f'{arm}_default.yaml'))
    mass = {'panda': 3.0, 'ur5': 5.0}[arm]
    com = [c + 0.06 for c in data['plant']['payload_com']]
    data['plant'].update(payload_mass=mass, payload_com=com,
                         payload_inertia=[round(mass * 0.01 / 6.0, 6)] * 3)
    path = tmp_path / f'{arm}_rated.yaml'
    path.write_text(yaml.safe_dump(data))
    return load_scenario(str(path))


def _expert(arm, rule=None, slopes=None):
    """Return the tde_nnftsmc gains of the arm's expert (its recipe, or ``rule``/``slopes``)."""
    from nnftsmc_ros.control.controllers import default_gains
    config = robot_config(TrainConfig(), arm, prior=True)
    base = config.design if slopes is None else CompensatorDesign(lambda_small=slopes)
    d = robot_design(UrdfModel.load(arm), rule or config.robot_design, base)[0]
    return {'kv': list(d.kv), 'a_max': list(d.a_max), 'lambda_small': d.lambda_small,
            'lambda_large': d.lambda_large, 'e_corner': d.e_corner,
            'kd': default_gains('ddpg_nnftsmc', arm)['kd']}


def test_panda_rated_payload_the_wrist_no_longer_loses_the_start(tmp_path):
    """Rated payload, 0.3 s: joint 5's E_s is a fraction of the old design's (its start)."""
    from dataclasses import replace
    from nnftsmc_ros.control.controllers import default_saturation
    from nnftsmc_ros.control.simulate import build_law, run_episode
    scn = _rated_corner('panda', tmp_path)
    rule = ROBOT_RECIPES['panda']['rule']
    # The recipe's expert with Panda's output stage (control.saturation), as deployed.
    law = build_law(scn, 'tde_nnftsmc', _expert('panda'))
    law.saturation = default_saturation('ddpg_nnftsmc', 'panda')
    m = run_episode(scn, law, steps=300).metrics()
    new = {'E_s': m['rms_position'], 'diverged_at': m['diverged_at']}
    old = tracking(scn, 'tde_nnftsmc', _expert('panda', replace(rule, a_max_cap=None), 400.0),
                   steps=300)
    assert new['diverged_at'] is None and old['diverged_at'] is None
    # rad (measured: new 0.010 (cap 70, 'allocate'; before: cap 40, 'clamp', 0.0085), old
    # 0.083 on joint 5; over 10 s 1.8e-3 and 1.5e-2)
    assert new['E_s'][4] < 0.25 * old['E_s'][4], (new['E_s'], old['E_s'])
