"""rollout_timing's MuJoCo rows: a one-line note without mujoco; with it, the same arm."""

import importlib.util

from nnftsmc_ros.arm.rollout_timing import mujoco_rows
from nnftsmc_ros.arm.urdf_model import UrdfModel
import numpy as np
import pytest

pytestmark = pytest.mark.unit

HAVE_MUJOCO = importlib.util.find_spec('mujoco') is not None


@pytest.mark.skipif(HAVE_MUJOCO, reason='mujoco is installed here: the skip path is not taken')
def test_without_mujoco_no_rows_and_a_one_line_note():
    rows, note = mujoco_rows(UrdfModel.load('panda'), steps=2, repeats=1)
    assert rows == [] and note.startswith('MuJoCo not timed') and '\n' not in note


@pytest.mark.skipif(not HAVE_MUJOCO, reason='mujoco is not installed (an optional package)')
def test_mujoco_panda_is_pinocchios_panda():
    import mujoco
    from nnftsmc_ros.arm.rollout_timing import mujoco_model
    model = UrdfModel.load('panda')
    m = mujoco_model(model, dt=0.001)
    assert (m.nq, m.nu, m.opt.timestep) == (7, 7, 0.001)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = np.clip(model.neutral() + rng.normal(0.0, 0.3, 7), model.position_lower,
                    model.position_upper)
        dq, tau = rng.normal(0.0, 1.0, 7), rng.uniform(-0.5, 0.5, 7) * model.effort_limit
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, dq, tau
        mujoco.mj_forward(m, d)
        expected = model.forward_dynamics(q, dq, tau)
        assert np.max(np.abs(d.qacc - expected)) < 1e-8 * max(1.0, np.max(np.abs(expected)))
