"""Metrics by hand (peak torque, reaching times), fixed law colours, figures and tables."""

import math

import numpy as np
import pytest

from nnftsmc_ros.control import metrics


def test_reaching_time_first_entry_and_stays_by_hand():
    dt = 0.5
    # joint 1 enters at k = 1, leaves at k = 2..3, re-enters at k = 4 and stays;
    # joint 2 enters at k = 2 and leaves again at the last tick (never settles).
    s = np.array([[1.0, 0.5],
                  [0.005, 0.2],
                  [0.02, -0.001],
                  [-0.5, 0.003],
                  [-0.009, 0.0],
                  [0.0, 0.0],
                  [0.001, 0.2]])
    first = metrics.reaching_time(s, dt)
    stays = metrics.reaching_time_stays(s, dt)
    assert first == pytest.approx([0.5, 1.0])
    assert metrics.reaching_time_first(s, dt) == pytest.approx(first)
    assert stays[0] == pytest.approx(2.0)
    assert math.isnan(stays[1])
    # |s| exactly at the threshold is outside the band; below from tick 0 gives 0.0
    edge = np.array([[0.0, 0.01], [0.0, 0.0]])
    assert metrics.reaching_time_stays(edge, dt) == pytest.approx([0.0, 0.5])
    # a NaN tick counts as outside the band
    gap = np.array([[0.0, 0.0], [float('nan'), 0.0], [0.0, 0.0]])
    assert metrics.reaching_time_stays(gap, dt) == pytest.approx([1.0, 0.0])
    out = metrics.summarize(s, s, s, 0 * s, 0 * s, s, dt)
    assert out['reaching_time'] == [0.5, 1.0]
    assert out['reaching_time_stays'] == [2.0, None]


def test_max_abs_torque_by_hand():
    tau = np.array([[3.0, -1.0], [-440.0, 2.0], [10.0, 1.5]])
    assert metrics.max_abs_torque(tau) == pytest.approx([440.0, 2.0])
    empty = metrics.max_abs_torque(np.empty((0, 2)))
    assert empty.shape == (2,) and np.isnan(empty).all()
    s = np.zeros((3, 2))
    out = metrics.summarize(s, s, tau, s, s, s, 0.1)
    assert out['max_abs_torque'] == [440.0, 2.0]
