"""rl_curves: axes from the RL stage's start, a band over every seed, a caption (issue 25)."""

import os

os.environ.setdefault('MPLBACKEND', 'Agg')

from nnftsmc_ros.learning.compensator import ActorWeights, save_checkpoint  # noqa: E402
from nnftsmc_ros.tools import rl_curves  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytestmark = pytest.mark.unit


def write_run(path, walls, joint2, start_tick=6000):
    """Write a checkpoint whose RL log validates every 1000 ticks from ``start_tick``."""
    log = [{'tick': start_tick + 1000 * i, 'wall_s': 60.0 + w,
            'validation': {'E_s': [0.05, e2], 'E_v': [0.3, 0.3]}}
           for i, (w, e2) in enumerate(zip(walls, joint2))]
    meta = {'config': {'n_envs': 64}, 'rl': {'log': log, 'config': {
        'validation_arms': 16, 'validation_s': 2.0, 'initial_error': [0.4, 1.2]}}}
    save_checkpoint(str(path), ActorWeights.random(), meta)
    return str(path)


def test_curves_start_at_0_and_the_band_covers_every_seed(tmp_path, capsys, monkeypatch):
    """The x axes start at the stage's start; the wall-time band reaches the longest seed."""
    from nnftsmc_ros.learning.compensator import load_checkpoint
    short = write_run(tmp_path / 'a.npz', [0.0, 50.0, 175.0], [0.03, 0.06, 0.2])
    long = write_run(tmp_path / 'b.npz', [0.0, 80.0, 160.0, 240.0], [0.03, 0.04, 0.1, 0.18])
    steps, wall, _es, _ev = rl_curves.curve(load_checkpoint(short)[1], 1)
    assert steps.tolist() == [0.0, 64000.0, 128000.0] and wall.tolist() == [0.0, 50.0, 175.0]
    fills = []
    import matplotlib.axes
    real = matplotlib.axes.Axes.fill_between

    def spy(self, x, *args, **kwargs):
        fills.append(np.asarray(x))
        return real(self, x, *args, **kwargs)
    monkeypatch.setattr(matplotlib.axes.Axes, 'fill_between', spy)
    out = tmp_path / 'c.png'
    assert rl_curves.main(['--joint', '2', '--output', str(out), short, long,
                           '--caption', 'Joint 2 is kept at its start actor.']) == 0
    assert out.read_bytes()[:4] == b'\x89PNG'
    steps_band, wall_band = fills
    assert steps_band[0] == 0.0 and steps_band[-1] == 3 * 64000.0
    assert wall_band[0] == 0.0 and wall_band[-1] == pytest.approx(240.0)  # not 175 s
    text = capsys.readouterr().out
    assert ('joint 2: mean held-out E_s 0.03 rad at the start -> 0.19 rad at the end (6.33x; '
            'worse at the end in 2 of 2 seeds)') in text
    assert 'starting 0.4-1.2 rad off the reference' in text
    assert 'Joint 2 is kept at its start actor.' in text


def test_on_grid_leaves_a_run_out_beyond_its_end():
    """A finished seed is NaN beyond its last point, not held flat (np.interp's default)."""
    runs = [('a', np.array([0.0, 1.0]), None, np.array([1.0, 3.0])),
            ('b', np.array([0.0, 2.0]), None, np.array([1.0, 1.0]))]
    ys = rl_curves.on_grid(np.array([0.0, 0.5, 2.0]), runs, 1, 3)
    assert ys[0, :2].tolist() == [1.0, 2.0] and np.isnan(ys[0, 2])
    assert ys[1].tolist() == [1.0, 1.0, 1.0]
