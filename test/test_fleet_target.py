"""The fleet's held-out error against a target: the crossing time from a monitor series (unit)."""

from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.tools.fleet import (crossing_entry, crossing_time, held_out_error,
                                     held_out_series, time_to_target,
                                     write_untrained_checkpoint)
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
    assert crossing_entry(HISTORY, 0.07) is HISTORY[4]
    assert crossing_entry(HISTORY, 0.01) is None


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


def test_fixed_eval_set_is_fixed_and_scores_actors(tmp_path):
    from nnftsmc_ros.learning.compensator import CompensatorDesign
    from nnftsmc_ros.tools.fleet import eval_error, eval_weights_log, fixed_eval_set
    from nnftsmc_ros.tools.fleet import save_weights_log
    shipped, _ = load_checkpoint(default_checkpoint_path())
    design = CompensatorDesign(tuple(shipped.feature_scale[0]), tuple(shipped.a_max))
    a = fixed_eval_set(design, arms=4, ticks=200, every=10)
    b = fixed_eval_set(design, arms=4, ticks=200, every=10)
    assert a[0].shape == (80, 2, 5) and a[1].shape == (80, 2)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    untrained, _ = load_checkpoint(write_untrained_checkpoint(str(tmp_path / 'u.npz')))
    err = eval_error(shipped, a)
    assert 0.0 <= err < eval_error(untrained, a)  # the trained actors are better
    # by hand: the worse joint's mean squared error of tanh(mu) to u*
    from nnftsmc_ros.learning.compensator import NumpyActors
    out = NumpyActors(shipped).forward((a[0] * shipped.feature_scale[None]).reshape(80, 10))
    assert err == pytest.approx(max(np.mean((out[:, j] - a[1][:, j]) ** 2) for j in (0, 1)))
    # a weights log as the monitor saves it (signed layouts) is scored version by version
    from nnftsmc_ros.learning.weights_auth import sign_layout
    log = []
    for t, w in ((1.0, untrained), (2.5, shipped)):
        data, dims = w.to_flat()
        log.append((t, data, sign_layout(b'k' * 32, data, dims, 'trainer', 7)))
    save_weights_log(str(tmp_path / 'w.npz'), log)
    scored = eval_weights_log(str(tmp_path / 'w.npz'), a)
    assert [(t, v) for t, v, _ in scored] == [(1.0, 0), (2.5, shipped.version)]
    assert scored[1][2] == pytest.approx(err)
