"""
Per-joint feature scales survive live learning and bag training (issue 22, URDF arms).

A URDF arm's checkpoint scales d_hat per joint (a_max_j / 8: Panda's 87 N m joints and its
12 N m wrists differ by 7x).  The live trainer and bag training used to take joint 1's row
for every joint, so the weights they published read the wrists' d_hat 7x too small (and the
controller's gate refused them for a layout that differs from the running one).
"""

import os

from nnftsmc_ros.learning.arm_design import arm_design
from nnftsmc_ros.learning.compensator import (ActorWeights, CompensatorDesign, joint_scales,
                                              load_checkpoint)
from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDA = os.path.join(ROOT, 'config', 'scenarios', 'panda_default.yaml')
CHECKPOINT = os.path.join(ROOT, 'checkpoints', 'ddpg_compensator_panda.npz')


def test_joint_scales_broadcast_one_row_and_refuse_other_shapes():
    one = (0.01, 0.5, 0.01, 50.0, 1.0)
    assert joint_scales(one, 3).shape == (3, 5) and np.all(joint_scales(one, 3) == one)
    rows = np.arange(1.0, 11.0).reshape(2, 5)
    assert np.array_equal(joint_scales(rows, 2), rows)
    with pytest.raises(ValueError, match='not one row or 3 rows'):
        joint_scales(rows, 3)


def test_a_design_with_per_joint_scales_round_trips_and_gives_them_to_its_weights():
    rows = np.arange(1.0, 36.0).reshape(7, 5)
    design = CompensatorDesign(rows, (50.0,) * 7, (10.0,) * 7)
    assert design.feature_scale == tuple(tuple(r) for r in rows.tolist())
    assert CompensatorDesign.from_dict(design.to_dict()) == design
    weights = ActorWeights.random(design, seed=0)
    assert np.array_equal(weights.feature_scale, rows)
    assert arm_design(7, 'panda', weights).feature_scale == design.feature_scale
    shared = ActorWeights.random(arm_design(7, 'panda'), seed=0)
    assert arm_design(7, 'panda', shared).feature_scale == tuple(shared.feature_scale[0])


def test_the_live_trainer_keeps_the_panda_checkpoint_s_per_joint_scales(tmp_path):
    shipped, _ = load_checkpoint(CHECKPOINT)
    assert not np.all(shipped.feature_scale == shipped.feature_scale[0])  # the case at hand
    cfg = OnlineConfig(scenario_file=PANDA, min_buffer=64, batch_size=32, guard='bc',
                       guard_own_rows=False)
    trainer = OnlineTrainer(cfg, CHECKPOINT, str(tmp_path / 'out.npz'), key=b'k' * 32)
    assert np.array_equal(trainer.scale, shipped.feature_scale)
    published = trainer.weights()
    assert np.array_equal(published.feature_scale, shipped.feature_scale)
    assert np.array_equal(published.a_max, shipped.a_max)
