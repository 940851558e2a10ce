"""
The time-delay expert of the URDF arms keeps its reaching loop stable (issue 22, accuracy).

The expert prior of ``train --robot`` (a* = D_tde - kv (e2 - e2_ref(e1)),
``learning.training.robot_design``) chattered on Panda's and UR5's light wrists where the
true inertia is below the nominal one (no payload, +20 % nominal model error, -10 % true
links: a corner of the training distribution): kv_j dt / m_j, the reaching term's loop gain
over one tick, was 1.5 on Panda's joint 7 and 1.26 on UR5's joint 6 (kv_min = 10 and 20 N m
s/rad on 0.0065 and 0.016 kg m^2), and m_j drops away from q0 (Panda joint 5, UR5 joint 1).
The recipes now scale those joints' kv (``RobotDesignRule.kv_scale``), and UR5's wrist kd
(eq. 11's kd s, whose slope grows with |e2|) is 20 (doc/n_joints_training.md, "The expert's
chatter").  The runs: tde_nnftsmc with the design's kv, a_max, lambda_small and the ddpg law's
kd, which is DDPG-NNFTSMC with the shipped prior actors at MLP = 0
(test_expert_prior.test_a_zero_residual_prior_actor_is_the_tde_nnftsmc_law).
"""

from dataclasses import replace

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.urdf_model import UrdfModel
from nnftsmc_ros.control.controllers import default_gains
from nnftsmc_ros.control.gain_sweep import tracking
from nnftsmc_ros.learning.training import (effective_inertia, robot_config, robot_design,
                                           RobotDesignRule, TrainConfig)
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit

#: Ticks of the corner run: the old design's wrist chatters from about tick 300.
STEPS = 1500


def design(arm, rule=None):
    """Return (design, model) of ``train --robot arm``'s recipe (``rule``: another rule)."""
    model = UrdfModel.load(arm)
    config = robot_config(TrainConfig(), arm, prior=True)
    return robot_design(model, rule or config.robot_design, config.design)[0], model


def expert_gains(arm, d, kd=None):
    """Return tde_nnftsmc gains equal to the expert of design ``d`` on ``arm``."""
    kd = default_gains('ddpg_nnftsmc', arm)['kd'] if kd is None else kd
    return {'kv': list(d.kv), 'a_max': list(d.a_max), 'lambda_small': d.lambda_small,
            'lambda_large': d.lambda_large, 'e_corner': d.e_corner, 'kd': kd}


def corner(arm, tmp_path):
    """Return the arm's default scenario with no payload, +20 % model error, -10 % links."""
    data = yaml.safe_load(open(f'config/scenarios/{arm}_default.yaml'))
    data['plant'].update(payload_mass=0.0, payload_com=[0.0, 0.0, 0.0],
                         payload_inertia=[0.0, 0.0, 0.0], inertia_error=-0.1)
    data['model_error'] = 0.2
    path = tmp_path / f'{arm}_corner.yaml'
    path.write_text(yaml.safe_dump(data))
    return load_scenario(str(path))


@pytest.mark.parametrize('arm', ['panda', 'ur5'])
def test_the_reaching_loop_gain_per_tick_is_below_0_7_at_the_neutral_pose(arm):
    """kv_j dt / m_j(q0) < 0.7 on every joint (before: 1.53 on Panda j7, 1.26 on UR5 j6)."""
    d, model = design(arm)
    gain = np.asarray(d.kv) * 1e-3 / effective_inertia(model)
    assert np.all(gain < 0.7), gain.round(3).tolist()
    old, _ = design(arm, replace(robot_config(TrainConfig(), arm).robot_design,
                                 kv_min={'panda': 10.0, 'ur5': 20.0}[arm], kv_scale=None))
    assert np.max(np.asarray(old.kv) * 1e-3 / effective_inertia(model)) > 1.2


def test_kv_scale_multiplies_the_rule_and_needs_one_factor_per_joint():
    """kv_j = c_j max(kv_min, kv_inertia m_j); a scale of another length is one line."""
    model = UrdfModel.load('panda')
    m = effective_inertia(model)
    rule = RobotDesignRule(kv_min=4.0, kv_scale=(1.0, 1.0, 1.0, 1.0, 0.25, 1.0, 1.0))
    d = robot_design(model, rule)[0]
    want = np.maximum(4.0, 400.0 * m) * np.array(rule.kv_scale)
    assert np.allclose(d.kv, want, rtol=0, atol=1e-12)
    assert d.kv[6] == 4.0 and abs(d.kv[4] - 100.0 * m[4]) < 1e-12
    with pytest.raises(ValueError, match=r'^kv_scale: expected one factor per joint \(7\), '
                                         r'got 6$'):
        robot_design(model, replace(rule, kv_scale=(1.0,) * 6))


@pytest.mark.parametrize('arm', ['panda', 'ur5'])
def test_the_expert_does_not_chatter_in_the_light_wrist_corner(arm, tmp_path):
    """The corner run: the wrist's TV stays small now; the old design's chatters."""
    scn = corner(arm, tmp_path)
    d, _ = design(arm)
    new = tracking(scn, 'tde_nnftsmc', expert_gains(arm, d), steps=STEPS)
    rule = replace(robot_config(TrainConfig(), arm).robot_design,
                   kv_min={'panda': 10.0, 'ur5': 20.0}[arm], kv_scale=None)
    old_d, _ = design(arm, rule)
    old = tracking(scn, 'tde_nnftsmc', expert_gains(arm, old_d, 10.0 if arm == 'panda'
                                                    else 160.0), steps=STEPS)
    assert new['diverged_at'] is None
    # N m/s, max over the joints (measured: now 173 Panda, 257 UR5, both on joint 2 as the
    # arm starts; the old designs 82,892 and 54,118); 2 tau_max / dt is 24,000 on Panda's wrists.
    assert max(new['TV']) < 600.0, new['TV']
    assert max(old['TV']) > 6000.0, old['TV']
