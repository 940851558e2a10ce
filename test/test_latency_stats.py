"""The latency statistics of the cyclictest-style report, on hand-made data (no rclpy)."""

import math

from nnftsmc_ros.reporting.latency import (format_stats, histogram, late_runs, latency_stats,
                                           longest_run, median_stats, percentile,
                                           plot_histograms)
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_longest_run_and_late_runs():
    """Runs of True counted by hand: edges, single values, none, all."""
    mask = [0, 1, 1, 0, 1, 0, 0, 1, 1, 1, 0, 1]
    assert longest_run(mask) == 3
    assert list(late_runs(mask)) == [2, 1, 3, 1]
    assert longest_run([1, 1, 1, 1]) == 4 and list(late_runs([1, 1, 1, 1])) == [4]
    assert longest_run([0, 0, 0]) == 0 and list(late_runs([0, 0])) == []
    assert longest_run([]) == 0
    assert longest_run([1]) == 1 and longest_run([0, 1]) == 1 and longest_run([1, 0]) == 1


def test_percentile_is_nearest_rank():
    """1..1000: p50 = 500, p99 = 990, p99.9 = 999, p100 = 1000; nan ignored; bad q refused."""
    values = np.arange(1, 1001, dtype=float)
    np.random.default_rng(0).shuffle(values)
    assert percentile(values, 50.0) == 500.0
    assert percentile(values, 99.0) == 990.0
    assert percentile(values, 99.9) == 999.0
    assert percentile(values, 100.0) == 1000.0
    assert percentile([3.0, np.nan, 1.0, 2.0], 50.0) == 2.0  # ceil(0.5 * 3) = 2nd of 1, 2, 3
    assert percentile([7.0], 99.9) == 7.0
    assert math.isnan(percentile([np.nan], 50.0))
    with pytest.raises(ValueError):
        percentile(values, 0.0)


def test_latency_stats_on_hand_made_run():
    """Ten periods, two unanswered, one answered late: every number checked by hand."""
    dt = 0.001
    latency = np.array([0.1, 0.2, 0.3, np.nan, np.nan, 0.25, 1.5, 0.1, 0.4, 0.2]) * 1e-3
    on_time = np.array([1, 1, 1, 0, 0, 1, 0, 1, 1, 1], dtype=bool)
    stats = latency_stats(latency, on_time)
    assert stats['periods'] == 10 and stats['answered'] == 8
    assert stats['on_time'] == 7 and stats['late'] == 3
    assert stats['on_time_share'] == pytest.approx(0.7)
    assert stats['longest_late_run'] == 2 and stats['late_runs_over_2'] == 0
    # Sorted answered latencies (ms): 0.1 0.1 0.2 0.2 0.25 0.3 0.4 1.5.
    assert stats['latency_ms_p50'] == pytest.approx(0.2)  # 4th of 8
    assert stats['latency_ms_p99'] == pytest.approx(1.5)  # 8th of 8
    assert stats['latency_ms_max'] == pytest.approx(1.5)
    assert stats['latency_ms_min'] == pytest.approx(0.1)
    assert stats['latency_ms_mean'] == pytest.approx(3.05 / 8)
    # Without on_time, the deadline dt decides: the unanswered and the 1.5 ms period are late.
    by_dt = latency_stats(latency, dt=dt)
    assert by_dt['on_time'] == 7 and by_dt['longest_late_run'] == 2
    line = format_stats('composed', stats)
    assert 'on time 70.000 %' in line and 'longest late run 2' in line
    with pytest.raises(ValueError):
        latency_stats(latency, on_time[:5])


def test_long_late_runs_are_counted():
    """A burst of 4 late periods and one of 3: longest 4, two runs over 2 periods."""
    on_time = np.ones(100, dtype=bool)
    on_time[10:14] = False
    on_time[50:53] = False
    on_time[70] = False
    stats = latency_stats(np.full(100, 1e-4), on_time)
    assert stats['longest_late_run'] == 4 and stats['late_runs_over_2'] == 2
    assert stats['on_time_share'] == pytest.approx(0.92)


def test_median_stats_and_histogram(tmp_path):
    """Medians over runs; histogram counts sum to the answered periods; the PNG is written."""
    runs = [{'on_time_share': 0.9, 'longest_late_run': 1}, {'on_time_share': 0.99,
            'longest_late_run': 5}, {'on_time_share': 0.95, 'longest_late_run': 2}]
    med = median_stats(runs)
    assert med['on_time_share'] == pytest.approx(0.95)
    assert med['longest_late_run'] == 2 and med['longest_late_run_worst'] == 5
    latency = np.array([5e-6, 15e-6, 15e-6, 0.95e-3, np.nan])
    edges, counts = histogram(latency, bin_us=10.0)
    assert counts.sum() == 4 and counts[0] == 1 and counts[1] == 2 and counts[-1] == 1
    assert edges[1] == pytest.approx(0.01)
    png = plot_histograms({'a': latency, 'b': latency * 2}, str(tmp_path / 'h.png'), dt=1e-3)
    with open(png, 'rb') as f:
        assert f.read(8) == b'\x89PNG\r\n\x1a\n'
