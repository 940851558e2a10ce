"""The fleet's held-out error against a target: the crossing time from a monitor series (unit)."""

from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.tools.fleet import (crossing_time, held_out_error, held_out_series,
                                     time_to_target, write_untrained_checkpoint)
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _entry(t, j1, j2):
    return {'t': t, 'transitions': 0, 'updates': 0, 'mse': [j1, j2]}


HISTORY = [_entry(0.5, None, None), _entry(1.0, 3.0, 0.5), {'t': 1.2},
           _entry(2.0, 0.9, 1.1), _entry(3.0, 0.04, 0.06), _entry(4.0, 0.03, 0.05),
           _entry(5.0, 0.2, 0.01)]


def test_held_out_error_is_the_worse_joint():
    assert held_out_error(_entry(1.0, 0.2, 0.5)) == 0.5
    assert held_out_error(_entry(1.0, None, 0.5)) is None
    assert held_out_error({'t': 1.0}) is None
    assert held_out_error({'t': 1.0, 'mse': [0.1]}) is None


def test_series_skips_entries_without_an_evaluation():
    assert held_out_series(HISTORY) == [(1.0, 3.0), (2.0, 1.1), (3.0, 0.06), (4.0, 0.05),
                                        (5.0, 0.2)]
    assert held_out_series(None) == []


def test_crossing_time_is_the_first_time_at_or_below():
    series = held_out_series(HISTORY)
    assert crossing_time(series, 0.05) == 4.0  # at the target counts
    assert crossing_time(series, 0.0501) == 4.0
    assert crossing_time(series, 0.07) == 3.0
    assert crossing_time(series, 5.0) == 1.0
    assert crossing_time(series, 0.01) is None  # 0.2 at t = 5: the worse joint decides
    assert crossing_time([], 1.0) is None


def test_time_to_target_counts_from_the_first_episode():
    state = {'started': 1000.0, 'history': HISTORY}
    # the monitor started at 1000 s (epoch); the first episode at 1001.5 s
    assert time_to_target(state, 0.07, 1001.5) == pytest.approx(1.5)
    assert time_to_target(state, 0.01, 1001.5) is None
    assert time_to_target({'history': HISTORY}, 0.07, 1001.5) is None


def test_untrained_checkpoint_has_the_shipped_design_and_version_0(tmp_path):
    shipped, _ = load_checkpoint(default_checkpoint_path())
    path = write_untrained_checkpoint(str(tmp_path / 'u.npz'), seed=3)
    fresh, meta = load_checkpoint(path)
    assert fresh.version == 0 and shipped.version > 0
    assert fresh.hidden == shipped.hidden
    np.testing.assert_array_equal(fresh.feature_scale, shipped.feature_scale)
    np.testing.assert_array_equal(fresh.a_max, shipped.a_max)
    assert not np.array_equal(fresh.layers[0][0][0], shipped.layers[0][0][0])
    again, _ = load_checkpoint(write_untrained_checkpoint(str(tmp_path / 'v.npz'), seed=3))
    np.testing.assert_array_equal(again.layers[1][2][0], fresh.layers[1][2][0])  # seeded
    assert meta['seed'] == 3
