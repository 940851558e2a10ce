"""The kernels' machine code bound once (kernels.entry_point) gives the dispatcher's floats."""

import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control import controllers, kernels
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.control.step import load_checkpoint_compensator
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(law_name, ticks):
    """Return a Panda episode's table and s (the shipped checkpoint for ddpg_nnftsmc)."""
    sc = load_scenario(os.path.join(ROOT, 'config', 'scenarios', 'panda_default.yaml'))
    comp = None
    if law_name == 'ddpg_nnftsmc':
        comp = load_checkpoint_compensator(
            sc, os.path.join(ROOT, 'checkpoints', 'ddpg_compensator_panda.npz'))
    law = build_law(sc, law_name, compensator=comp)
    episode = run_episode(sc, law, steps=ticks)
    return np.column_stack([episode.table(), episode.s]), law


@pytest.mark.parametrize('law_name', ['ddpg_nnftsmc', 'nnftsmc'])
def test_bound_machine_code_gives_the_dispatchers_floats(monkeypatch, law_name):
    # 400 ticks of panda_default: ddpg_nnftsmc's first ticks saturate ('allocate' acts).
    stage = controllers.limit_torque
    calls = []
    monkeypatch.setattr(controllers, 'limit_torque',
                        lambda *arguments: calls.append(1) or stage(*arguments))
    direct, law = _run(law_name, 400)
    assert bool(calls) == (law_name == 'ddpg_nnftsmc')
    if kernels.COMPILED:
        assert type(law._surfaces) is not type(kernels.nnftsmc_surfaces)  # bound, not dispatched
    monkeypatch.setattr(kernels, 'entry_point', lambda function, *arguments: function)
    dispatched, law = _run(law_name, 400)
    assert law._surfaces is kernels.nnftsmc_surfaces
    assert np.array_equal(direct, dispatched)  # every float of the table and of s


def test_entry_point_is_the_function_without_numba(monkeypatch):
    monkeypatch.setattr(kernels, 'numba', None)
    assert kernels.entry_point(kernels.plant_stage, 1, np.zeros(2), np.zeros((17, 2)),
                               0.001) is kernels.plant_stage
