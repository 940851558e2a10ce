"""
Per-period latency statistics and histograms of the control loop, in the manner of cyclictest.

Definitions (also in doc/results.md, "Performance"):

- Period k of a real-time run starts when arm_sim publishes state k (steady clock, P_k);
  arm_sim integrates step k (holding the latest command over [t_k, t_k + dt), ZOH) one period
  later, at S_k = P_k + dt (its loop sleeps to the end of each period).
- Latency L_k = A_k - P_k, where A_k is the arrival at arm_sim of the command the controller
  computed from state k (paired through the controller's send stamp, see
  ``nnftsmc_ros.tools.ros_benchmark.paired_latency``).
- Period k is **on time** when that command arrived before step k, A_k <= S_k: the torque
  held over [t_k, t_k + dt) is then the one computed from state k (the loop closed within
  one period, L_k < S_k - P_k ~ dt).  A period whose state was never answered (dropped, or
  stepped over by a catch-up after a late wake-up) is late and has no latency.
- Percentiles are nearest-rank (the smallest latency that at least q % of the answered periods
  do not exceed; a value that occurred), over the answered periods.
- The longest late run is the largest number of consecutive late periods: what a plant sees
  as a gap in control (cyclictest reports the worst case, not the mean, for the same reason).

Pure numpy (matplotlib only in :func:`plot_histograms`); imports no rclpy.
"""

import math

import numpy as np

#: Percentiles reported, %.
PERCENTILES = (50.0, 99.0, 99.9)


def percentile(values, q):
    """Return the nearest-rank percentile ``q`` (0 < q <= 100 %) of the values; nan if none."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if not len(values):
        return math.nan
    if not 0.0 < q <= 100.0:
        raise ValueError(f'percentile must be in (0, 100], got {q!r}')
    # 1-based nearest rank; rounded first, so that 99.9 % of 1000 is rank 999, not 1000.
    rank = max(1, int(math.ceil(round(q * len(values) / 100.0, 9))))
    return float(np.partition(values, rank - 1)[rank - 1])


def longest_run(mask):
    """Return the length of the longest run of consecutive True values in ``mask``."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return 0
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.diff(padded)
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((ends - starts).max())


def late_runs(mask):
    """Return the lengths of all runs of consecutive True values (late periods), in order."""
    mask = np.asarray(mask, dtype=bool)
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.diff(padded)
    return (np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)).astype(int)


def latency_stats(latency_s, on_time=None, dt=None):
    """
    Return the cyclictest-style summary of one run.

    Parameters
    ----------
    latency_s : array (n,)
        L_k per period, s; nan for a period never answered.
    on_time : array of bool (n,) or None
        Whether period k was on time (A_k <= S_k).  None (lockstep: no deadline): from
        ``dt`` if given (L_k < dt), else not reported.
    dt : float or None
        The period, s.

    Returns
    -------
    dict
        ``periods``, ``answered``, ``latency_ms_min`` / ``_p50`` / ``_p99`` / ``_p99_9`` /
        ``_max`` (ms, nearest rank), ``latency_ms_mean``; with a deadline also ``on_time``
        (count), ``on_time_share``, ``late``, ``longest_late_run``, ``late_runs_over_2``
        (runs of more than 2 late periods).

    """
    latency_s = np.asarray(latency_s, dtype=float)
    answered = np.isfinite(latency_s)
    ms = latency_s[answered] * 1e3
    stats = {'periods': int(len(latency_s)), 'answered': int(answered.sum())}
    if len(ms):
        stats.update({
            'latency_ms_min': float(ms.min()),
            'latency_ms_mean': float(ms.mean()),
            'latency_ms_p50': percentile(ms, 50.0),
            'latency_ms_p99': percentile(ms, 99.0),
            'latency_ms_p99_9': percentile(ms, 99.9),
            'latency_ms_max': float(ms.max()),
        })
    if on_time is None and dt is not None:
        on_time = answered & (np.nan_to_num(latency_s, nan=np.inf) < dt)
    if on_time is not None:
        on_time = np.asarray(on_time, dtype=bool)
        if on_time.shape != latency_s.shape:
            raise ValueError(f'on_time has shape {on_time.shape}, latency {latency_s.shape}')
        late = ~on_time
        runs = late_runs(late)
        stats.update({
            'on_time': int(on_time.sum()),
            'on_time_share': float(on_time.mean()) if len(on_time) else math.nan,
            'late': int(late.sum()),
            'longest_late_run': int(runs.max()) if len(runs) else 0,
            'late_runs_over_2': int(np.sum(runs > 2)),
        })
    return stats


def median_stats(runs):
    """Return the median over runs of every numeric entry of :func:`latency_stats` dicts."""
    keys = sorted({k for r in runs for k, v in r.items() if isinstance(v, (int, float))})
    out = {}
    for key in keys:
        values = [r[key] for r in runs if key in r and r[key] == r[key]]
        if values:
            out[key] = float(np.median(values))
    if runs and any('longest_late_run' in r for r in runs):
        out['longest_late_run_worst'] = int(max(r.get('longest_late_run', 0) for r in runs))
    return out


def histogram(latency_s, bin_us=10.0, max_ms=None):
    """
    Return (bin edges in ms, counts) of the answered latencies, cyclictest's histogram.

    Bins of ``bin_us`` microseconds from 0; the last bin ends at ``max_ms`` (default: just
    above the largest latency); latencies above it are counted in the last bin.
    """
    ms = np.asarray(latency_s, dtype=float)
    ms = ms[np.isfinite(ms)] * 1e3
    width = bin_us * 1e-3
    top = max_ms if max_ms is not None else (ms.max() if len(ms) else width)
    n_bins = max(1, int(math.ceil(top / width)))
    edges = np.arange(n_bins + 1) * width
    counts, _ = np.histogram(np.clip(ms, 0.0, edges[-1] - 1e-12), bins=edges)
    return edges, counts


def format_stats(name, stats):
    """Return one line of the report for ``stats`` (of :func:`latency_stats`)."""
    def ms(key):
        value = stats.get(key)
        return 'n/a' if value is None or value != value else f'{value:.3f}'
    text = (f'{name}: {stats.get("periods", 0):.0f} periods; latency ms p50 {ms("latency_ms_p50")}'
            f' p99 {ms("latency_ms_p99")} p99.9 {ms("latency_ms_p99_9")} max '
            f'{ms("latency_ms_max")}')
    if 'on_time_share' in stats:
        text += (f'; on time {100.0 * stats["on_time_share"]:.3f} %, longest late run '
                 f'{stats["longest_late_run"]:g}')
        if 'longest_late_run_worst' in stats:
            text += f' (worst run {stats["longest_late_run_worst"]})'
    return text


def plot_histograms(latencies, path, dt=None, bin_us=10.0, title=None):
    """
    Write the latency histograms of several modes to one PNG, log-scale counts.

    ``latencies``: {mode name: latency array (s)}.  A dashed line marks the period ``dt``
    (the on-time deadline of the real-time modes).  Returns ``path``.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    arrays = {name: np.asarray(v, dtype=float) for name, v in latencies.items()}
    finite = [a[np.isfinite(a)] for a in arrays.values()]
    top = max([a.max() * 1e3 for a in finite if len(a)] + [(dt or 0.0) * 1e3, bin_us * 1e-3])
    fig, ax = plt.subplots(figsize=(9, 5))
    for name, values in arrays.items():
        edges, counts = histogram(values, bin_us=bin_us, max_ms=top * 1.02)
        if counts.sum():
            ax.stairs(np.where(counts > 0, counts, np.nan), edges, label=name)
    if dt:
        ax.axvline(dt * 1e3, color='k', linestyle='--', linewidth=1,
                   label=f'period {dt * 1e3:g} ms (deadline)')
    ax.set_yscale('log')
    ax.set_xlabel('latency: state published -> its command received by arm_sim (ms)')
    ax.set_ylabel(f'periods per {bin_us:g} us bin')
    ax.set_title(title or 'Per-period latency')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
