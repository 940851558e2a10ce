"""
Results, tables and figures in the manner of the paper's Tables 4-5 and Figures 4-8.

Used by the benchmark, the demo and the report; imports no rclpy.  Figures are written with
matplotlib's Agg backend (no display needed).
"""

import json
import math
import os
import zlib

import numpy as np


#: The paper's Tables 4 and 5 (RMS over its unstated scenario): E_s1, E_s2 (rad),
#: E_v1, E_v2 (rad/s).  NNFTSMC alone is not tabulated in the paper.
PAPER_RESULTS = {
    'tsmc': {'rms_position': [0.6083, 0.3986], 'rms_velocity': [3.1022, 2.0766]},
    'ntsmc': {'rms_position': [0.6449, 0.4288], 'rms_velocity': [3.9493, 2.6833]},
    'rbf_smc': {'rms_position': [0.4459, 0.1151], 'rms_velocity': [3.5170, 0.9385]},
    'ddpg_nnftsmc': {'rms_position': [0.0690, 0.0757], 'rms_velocity': [0.5416, 0.4756]},
}

#: Display names of the laws; :func:`law_label` covers names not listed here.
LABELS = {'tsmc': 'TSMC', 'ntsmc': 'NTSMC', 'rbf_smc': 'RBF-SMC', 'nnftsmc': 'NNFTSMC',
          'ddpg_nnftsmc': 'DDPG-NNFTSMC', 'tde_nnftsmc': 'TDE-NNFTSMC'}

#: One fixed colour per law (matplotlib's tab10), the same in every figure whatever subset
#: of laws is plotted.  :func:`law_color` gives names not listed here a colour of their own.
LAW_COLORS = {'tsmc': '#1f77b4', 'ntsmc': '#ff7f0e', 'rbf_smc': '#2ca02c',
              'nnftsmc': '#d62728', 'ddpg_nnftsmc': '#9467bd', 'tde_nnftsmc': '#8c564b'}
#: Colours for law names without an entry in LAW_COLORS (picked by a stable hash).
EXTRA_COLORS = ('#e377c2', '#17becf', '#bcbd22', '#7f7f7f', '#393b79', '#ad494a')
#: Colour and style of the reference q_d, dq_d.
REFERENCE_STYLE = {'color': 'black', 'linestyle': '--', 'linewidth': 1.0}

#: Figure file names (paper's Figures 4-8) and what each plots.
FIGURES = (
    ('fig4_positions.png', 'Trajectory tracking positions', 'q', 'rad'),
    ('fig5_speeds.png', 'Trajectory tracking speeds', 'dq', 'rad/s'),
    ('fig6_position_errors.png', 'Position tracking errors', 'e1', 'rad'),
    ('fig7_speed_errors.png', 'Speed tracking errors', 'e2', 'rad/s'),
    ('fig8_torques.png', 'Control input signals', 'tau', 'N m'),
)


def _scenario_key(scenario):
    return (scenario.duration, scenario.dt, tuple(scenario.position), tuple(scenario.velocity),
            tuple(scenario.reference.joints), scenario.params, scenario.model_error,
            scenario.torque_limit)


def is_paper_scenario(scenario):
    """
    Return whether ``scenario`` is the paper's default one (``paper_default.yaml``).

    Compared by content (duration, dt, initial state, reference, plant, model error, torque
    limit), not by name or path: only then are the paper's Tables 4-5 a meaningful context.
    """
    from ..arm.scenario import load_scenario, ScenarioError
    try:
        return _scenario_key(scenario) == _scenario_key(load_scenario(None))
    except ScenarioError:
        return False


def law_label(name):
    """Return the display name of a law (``LABELS``, else the name in capitals)."""
    return LABELS.get(name, name.upper().replace('_', '-'))


def law_color(name):
    """
    Return the fixed colour of a law, as a matplotlib colour string.

    Depends on the name only: a law keeps its colour in any ``--controllers`` subset and in
    every figure.  Names not in :data:`LAW_COLORS` get one of :data:`EXTRA_COLORS` chosen by
    a CRC-32 of the name (stable across runs, unlike ``hash``).
    """
    if name in LAW_COLORS:
        return LAW_COLORS[name]
    return EXTRA_COLORS[zlib.crc32(name.encode('utf-8')) % len(EXTRA_COLORS)]


def _fmt(value, digits=4):
    """
    Return ``value`` with ``digits`` decimals, or 2 significant digits when it is smaller.

    A small non-zero value never prints as 0.0000 (3.2e-05 stays 3.2e-05); >= 1000: no
    decimals.
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if abs(value) >= 1000:
        return f'{value:.0f}'
    if value != 0 and abs(value) < 10.0 ** (1 - digits):
        return f'{value:.2g}'
    return f'{value:.{digits}f}'


def _pair(m, key):
    """Return the per-joint list ``m[key]``, or Nones (one per joint) for a missing metric."""
    return m.get(key) or [None] * len(m['rms_position'])


def results_table(results, paper=True):
    """
    Return Tables 4 and 5 (ours, and the paper's beside when ``paper``), effort and timing.

    ``results`` maps controller name to the metric dict of :meth:`Episode.metrics`.  The
    paper's numbers belong to its own scenario: pass ``paper=False`` for any other scenario
    (the columns are left out).  t_enter: first entry into |s| < 0.01; t_stay: from when it
    stays there; peak: max |tau|.
    """
    n = max((len(m['rms_position']) for m in results.values()), default=2)
    joints = range(1, n + 1)
    head = ['controller']
    for key in ('E_s', 'E_v'):
        for j in joints:
            head += [f'{key}{j} ours', f'{key}{j} paper'] if paper else [f'{key}{j}']
    for key, unit in (('TV', ' N m/s'), ('peak', ' N m'), ('t_enter', ' s'), ('t_stay', ' s')):
        head += [f'{key}{j}{unit}' for j in joints]
    head += ['p99 us', 'ticks/s']
    rows = []
    for name, m in results.items():
        ref = PAPER_RESULTS.get(name, {})
        row = [law_label(name)]
        for key in ('rms_position', 'rms_velocity'):
            for j in range(n):
                row.append(_fmt(m[key][j]))
                if paper:
                    row.append(_fmt(ref.get(key, [None] * n)[j]))
        row += [_fmt(v, 1) for v in m['torque_tv_per_s']]
        row += [_fmt(v, 1) for v in _pair(m, 'max_abs_torque')]
        row += [_fmt(v, 3) for v in m['reaching_time']]
        row += [_fmt(v, 3) for v in _pair(m, 'reaching_time_stays')]
        row += [_fmt(m.get('compute_us_p99'), 1), _fmt(m.get('ticks_per_second'), 0)]
        rows.append(row)
    widths = [max(len(head[i]), *(len(r[i]) for r in rows)) for i in range(len(head))]
    fmt = '  '.join('{:>%d}' % w for w in widths)
    return '\n'.join([fmt.format(*head)] + [fmt.format(*r) for r in rows])


def write_json(path, doc, indent=2, allow_nan=True):
    """
    Write ``doc`` to ``path`` as JSON (UTF-8, ``indent``), as every tool writes its results.

    ``allow_nan=False`` refuses NaN / Infinity (ValueError: strict JSON, the benchmark's
    ``results.json``); by default they are written as ``NaN`` / ``Infinity``, like
    :func:`json.dump`.
    """
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=indent, allow_nan=allow_nan)


def write_results(path, scenario_name, results, extra=None):
    """Write ``results.json`` in the benchmark schema."""
    doc = {'scenario': scenario_name, 'controllers': results}
    if extra:
        doc.update(extra)
    write_json(path, doc, indent=2, allow_nan=False)


def _series(episode, key):
    if key == 'q':
        return episode.q, episode.qd
    if key == 'dq':
        return episode.dq, episode.dqd
    if key == 'e1':
        return episode.q - episode.qd, None
    if key == 'e2':
        return episode.dq - episode.dqd, None
    return episode.tau, None


def transient_time(episodes):
    """
    Return the length (s) of the start-up transient kept out of the linear y-ranges.

    5 % of the longest run, at least 50 ms: 0.5 s of the 10 s default scenario, where the
    laws reach their surfaces in 0.3-1.7 s and DDPG-NNFTSMC's 440 N m start-up torque has
    decayed below 72 N m after 0.1 s.
    """
    ends = [float(ep.t[-1]) for ep in episodes.values() if len(ep.t)]
    return max(0.05, 0.05 * max(ends, default=0.0))


def robust_ylim(curves, t_skip, margin=0.08, keep_full=1.5):
    """
    Return (low, high, clipped) y-limits of ``curves`` [(t, y), ...] for a linear panel.

    The range of the samples with t >= ``t_skip`` (so the start-up transient does not set
    the scale), widened by ``margin`` of it; the full range instead when it is at most
    ``keep_full`` times that one (nothing worth hiding).  ``clipped``: some sample is outside.
    """
    late = [y[np.asarray(t) >= t_skip] for t, y in curves]
    late = np.concatenate([v[np.isfinite(v)] for v in late]) if late else np.empty(0)
    full = np.concatenate([np.asarray(y)[np.isfinite(y)] for _t, y in curves])
    if not full.size:
        return -1.0, 1.0, False
    f_lo, f_hi = float(full.min()), float(full.max())
    lo, hi = (float(late.min()), float(late.max())) if late.size else (f_lo, f_hi)
    if f_hi - f_lo <= keep_full * (hi - lo) or hi <= lo:
        lo, hi = f_lo, f_hi
    pad = margin * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    lo, hi = lo - pad, hi + pad
    return lo, hi, bool(f_lo < lo or f_hi > hi)


def _log_ylim(curves, t_skip, decades=6):
    """Return y-limits of a log |y| panel: the 1st percentile of the late |y| up to the max."""
    values = [np.abs(np.asarray(y)[np.asarray(t) >= t_skip]) for t, y in curves]
    values = np.concatenate(values) if values else np.empty(0)
    values = values[np.isfinite(values) & (values > 0)]
    every = np.concatenate([np.abs(np.asarray(y)) for _t, y in curves])
    every = every[np.isfinite(every) & (every > 0)]
    if not every.size:
        return 1e-6, 1.0
    top = float(every.max()) * 2.0
    low = float(np.percentile(values, 1)) if values.size else float(every.min())
    low = max(low / 2.0, top * 10.0 ** -decades)
    return 10.0 ** math.floor(math.log10(low)), top


def _off_scale_note(ax, curves, lo, hi, unit):
    """Write what lies outside a panel's y-range into its corner (min/max and when)."""
    notes = []
    for label, pick, bad in (('min', np.argmin, lambda v: v < lo),
                             ('max', np.argmax, lambda v: v > hi)):
        best = None
        for t, y in curves:
            if not len(y):
                continue
            k = int(pick(y))
            if bad(y[k]) and (best is None or (y[k] < best[1] if label == 'min'
                                               else y[k] > best[1])):
                best = (t[k], y[k])
        if best is not None:
            notes.append(f'{label} {best[1]:.3g} {unit} at t = {best[0]:.2f} s')
    if notes:
        ax.text(0.995, 0.02, 'off scale: ' + '; '.join(notes), transform=ax.transAxes,
                ha='right', va='bottom', fontsize=7, color='0.3',
                bbox={'facecolor': 'white', 'edgecolor': 'none', 'alpha': 0.8, 'pad': 1.0})


def _legend_outside(fig, axes_for_handles):
    """Put one legend for the whole figure below the panels (never over the data)."""
    handles, labels = [], []
    for ax in axes_for_handles:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc='outside lower center', ncol=min(len(labels), 7),
                   fontsize=8, frameon=False)


def running_max_abs(y, width):
    """Return max |y| over the centred window of ``width`` samples at every sample."""
    y = np.abs(np.asarray(y, dtype=float))
    width = int(width)
    if width <= 1 or y.size == 0:
        return y
    half = width // 2
    padded = np.pad(y, (half, width - 1 - half), mode='edge')
    return np.lib.stride_tricks.sliding_window_view(padded, width).max(axis=1)


def envelope_window(episodes):
    """Return the window (s) of the log |e| envelopes: 1 % of the longest run, >= 10 ms."""
    ends = [float(ep.t[-1]) for ep in episodes.values() if len(ep.t)]
    return max(0.01, 0.01 * max(ends, default=0.0))


def _plot_laws(ax, episodes, key, j, envelope=None, reference=True):
    """
    Draw joint ``j`` of every law (fixed colours), the reference once; return the curves.

    ``envelope`` (s): draw max |y| over windows of that length instead of y (log panels:
    the error's size without the dips of its zero crossings).
    """
    curves, reference_of = [], None
    for name, ep in episodes.items():
        y, ref = _series(ep, key)
        values = y[:, j]
        if envelope is not None:
            values = running_max_abs(values, round(envelope / ep.dt) if ep.dt else 1)
        ax.plot(ep.t, values, color=law_color(name), label=law_label(name), linewidth=0.9)
        curves.append((ep.t, values))
        if reference_of is None and ref is not None:
            reference_of = (ep.t, ref[:, j])
    if reference and envelope is None and reference_of is not None:
        ax.plot(*reference_of, label='reference', zorder=5, **REFERENCE_STYLE)
        curves.append(reference_of)
    return curves


def joint_titles(n, joint_names=None):
    """
    Return the title of each of ``n`` joints: the model's joint names, else 'joint 1' ...

    ``joint_names`` must hold n names (ValueError otherwise: a figure would mislabel joints).
    """
    if joint_names is None:
        return [f'joint {j + 1}' for j in range(n)]
    names = [str(name) for name in joint_names]
    if len(names) != n:
        raise ValueError(f'{len(names)} joint names for {n} joints')
    return names


def paper_layout(n, joint_names):
    """
    Return whether the figures keep the paper arm's compact two-joint layout.

    Two joints without model names (the paper's arm: its figures are those of the paper's
    Figures 4-8 as before); any other arm gets one titled panel per joint
    (:func:`joint_grid`).
    """
    return n == 2 and joint_names is None


def grid_shape(n):
    """Return (rows, columns) of one panel per joint: one column up to 3 joints, else two."""
    cols = 1 if n <= 3 else 2
    return math.ceil(n / cols), cols


def joint_grid(plt, n, joint_names, width=12.0, row_height=2.3):
    """
    Return (figure, [axes of joint j]) of one panel per joint on a shared time axis.

    The panels fill a :func:`grid_shape` grid row by row, each titled with its joint's name;
    a left-over cell is switched off and the panel above it shows the time ticks.
    """
    rows, cols = grid_shape(n)
    fig, grid = plt.subplots(rows, cols, figsize=(width, 1.0 + row_height * rows),
                             sharex=True, layout='constrained', squeeze=False)
    cells = [grid[r][c] for r in range(rows) for c in range(cols)]
    for ax, name in zip(cells, joint_titles(n, joint_names)):
        ax.set_title(name, loc='left', fontsize=10, fontweight='bold')
    for ax in cells[n:]:
        ax.set_axis_off()
    bottom = {}
    for k in range(n):
        bottom[k % cols] = cells[k]
    for ax in bottom.values():
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel('t [s]')
    return fig, cells[:n]


def _tracking_figure(plt, episodes, title, key, unit, joint_names=None):
    """Figures 4-5: q (dq) of every law over the reference, one panel per joint."""
    n = _joints(episodes)
    if paper_layout(n, joint_names):
        fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout='constrained')
        labels = [f'joint {j + 1} [{unit}]' for j in range(n)]
        axes[-1].set_xlabel('t [s]')
    else:
        fig, axes = joint_grid(plt, n, joint_names)
        labels = [f'{key} [{unit}]'] * n
    for j, ax in enumerate(axes):
        _plot_laws(ax, episodes, key, j)
        ax.set_ylabel(labels[j])
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    _legend_outside(fig, axes)
    return fig


def _joints(episodes):
    """Return the number of joints of the episodes (2 when there are none)."""
    return max((ep.q.shape[1] for ep in episodes.values()), default=2)


def _error_figure(plt, episodes, title, key, unit, t_skip, joint_names=None):
    """
    Figures 6-7: the error per joint (one row each), linear (left) and as log |e| (right).

    Linear panels take their y-range from t >= ``t_skip`` (the start-up transient is marked
    off scale); the log panels show everything, so errors that differ by decades (DDPG-
    NNFTSMC against the switching laws) are all readable.  They draw the envelope
    max |e| over windows of :func:`envelope_window` (0.1 s for 10 s runs).  Other arms than
    the paper's (:func:`paper_layout`): each row's linear panel is titled with its joint, the
    columns are described in the figure's title.
    """
    n = _joints(episodes)
    paper = paper_layout(n, joint_names)
    fig, axes = plt.subplots(n, 2, figsize=(12, 7) if paper else (12, 1.2 + 1.8 * n),
                             sharex=True, layout='constrained', squeeze=False)
    symbol = 'e1 = q - q_d' if key == 'e1' else 'e2 = dq - dq_d'
    window = envelope_window(episodes)
    names = joint_titles(n, joint_names)
    any_clipped = False
    for j in range(n):
        ax, ax_log = axes[j]
        curves = _plot_laws(ax, episodes, key, j)
        lo, hi, clipped = robust_ylim(curves, t_skip)
        any_clipped = any_clipped or clipped
        ax.set_ylim(lo, hi)
        if clipped:
            _off_scale_note(ax, curves, lo, hi, unit)
        ax.axhline(0.0, color='0.5', linewidth=0.6)
        log_curves = _plot_laws(ax_log, episodes, key, j, envelope=window)
        ax_log.set_yscale('log')
        ax_log.set_ylim(*_log_ylim(log_curves, t_skip))
        if paper:
            ax.set_ylabel(f'joint {j + 1}: {symbol} [{unit}]')
            ax_log.set_ylabel(f'joint {j + 1}: |{symbol.split(" ")[0]}| [{unit}]')
        else:
            ax.set_ylabel(f'{symbol} [{unit}]')
            ax_log.set_ylabel(f'|{symbol.split(" ")[0]}| [{unit}]')
            ax.set_title(names[j], loc='left', fontsize=10, fontweight='bold')
        for a in (ax, ax_log):
            a.grid(True, alpha=0.3)
            a.grid(True, which='minor', axis='y', alpha=0.1)
    linear = (f'linear, y-range from t >= {t_skip:.2g} s (start-up transient off scale)'
              if any_clipped else 'linear')
    log = f'|error|, log scale, max over {window:.2g} s windows (all of the run)'
    if paper:
        axes[0][0].set_title(linear, fontsize=9)
        axes[0][1].set_title(log, fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel('t [s]')
    if paper:
        fig.suptitle(title)
    else:  # the joints' names title the panels: the columns are described above them
        fig.suptitle(f'{title}\nleft: {linear}; right: {log}', fontsize=11)
    _legend_outside(fig, axes[0])
    return fig


def saturated(tau, min_ticks=2):
    """
    Return the mask of the ticks where the torque sits at its limit (saturated).

    The torque a run records is the one applied, clamped to the limit: a clamped torque is
    exactly +/- the limit, so the peak |tau| held on at least ``min_ticks`` ticks is the limit
    (an unclamped float torque does not repeat its peak exactly).  All False otherwise.
    """
    tau = np.abs(np.asarray(tau, dtype=float))
    if not tau.size:
        return np.zeros(0, dtype=bool)
    held = tau == tau.max()
    return held if tau.max() > 0 and held.sum() >= min_ticks else np.zeros_like(held)


def _torque_figure(plt, episodes, title, unit, t_skip, joint_names=None):
    """
    Figure 8: one row per law, one column per joint, shared y-range per joint.

    The y-range comes from t >= ``t_skip`` over all laws, so one law's start-up spike does
    not flatten the others; each panel names its peak |tau| and when it happened, or, where
    the torque sits at the limit (:func:`saturated`), says "saturated" in red and marks
    those ticks.  Other arms than the paper's (:func:`paper_layout`): 3 in per joint column,
    panels titled with the joint's name, the law named on each row's y-label, a shorter note
    inside the panel's top right corner.
    """
    rows = max(1, len(episodes))
    n = _joints(episodes)
    paper = paper_layout(n, joint_names)
    names = joint_titles(n, joint_names)
    fig, axes = plt.subplots(rows, n, figsize=(12 if paper else 3.0 * n, 1.25 + 1.45 * rows),
                             sharex=True, sharey='col', layout='constrained', squeeze=False)
    any_clipped = False
    for j in range(n):
        curves = [(ep.t, ep.tau[:, j]) for ep in episodes.values()]
        lo, hi, clipped = robust_ylim(curves, t_skip, keep_full=1.2) if curves else (-1, 1, 0)
        any_clipped = any_clipped or clipped
        for row, (name, ep) in enumerate(episodes.items()):
            ax = axes[row][j]
            tau = ep.tau[:, j]
            ax.plot(ep.t, tau, color=law_color(name), linewidth=0.6, label=law_label(name))
            ax.set_ylim(lo, hi)
            ax.axhline(0.0, color='0.5', linewidth=0.6)
            ax.grid(True, alpha=0.3)
            ax.set_title(f'{law_label(name)}, joint {j + 1}' if paper else names[j],
                         loc='left', fontsize=8, color=law_color(name), fontweight='bold')
            if len(tau):
                note = _peak_note(ax, ep.t, tau, unit, lo, hi, paper)
                color = 'red' if saturated(tau).any() else '0.3'
                if paper:
                    ax.set_title(note, loc='right', fontsize=7, color=color)
                else:  # inside the panel, below the joint's name
                    ax.text(0.99, 0.97, note, transform=ax.transAxes, ha='right', va='top',
                            fontsize=7, color=color, bbox={'facecolor': 'white', 'alpha': 0.8,
                                                           'edgecolor': 'none', 'pad': 1.0})
            if paper:
                ax.set_ylabel(f'tau{j + 1} [{unit}]', fontsize=8)
            elif j == 0:
                ax.set_ylabel(f'{law_label(name)}\ntau [{unit}]', fontsize=8,
                              color=law_color(name), fontweight='bold')
        axes[-1][j].set_xlabel('t [s]')
    scale = (f'shared y-range per joint from t >= {t_skip:.2g} s' if any_clipped
             else 'shared y-range per joint')
    fig.suptitle(f'{title}: one panel per law, {scale}', fontsize=11)
    return fig


def _peak_note(ax, t, tau, unit, lo, hi, long=True):
    """
    Return a torque panel's note: its peak |tau| and when, or where it is saturated.

    Saturated ticks (:func:`saturated`) are marked red on ``ax``.  ``long``: the paper
    arm's wording; else a shorter one that fits a 3 in panel.
    """
    k = int(np.argmax(np.abs(tau)))
    held = saturated(tau)
    if held.any():
        at = t[held]
        ax.plot(at, tau[held], linestyle='none', marker='.', markersize=2.5,
                color='red', label='_saturated')
        peak = (f'saturated: |tau| = {abs(tau[k]):.0f} {unit} (the limit) on '
                f'{int(held.sum())} ticks, t = {at[0]:.2f}-{at[-1]:.2f} s' if long else
                f'saturated: {abs(tau[k]):.3g} {unit}, {int(held.sum())} ticks')
    else:
        peak = (f'peak |tau| {abs(tau[k]):.0f} {unit} at t = {t[k]:.2f} s' if long else
                f'peak {abs(tau[k]):.3g} {unit} at {t[k]:.2f} s')
    if tau[k] < lo or tau[k] > hi:
        peak += ' (off scale)'
    return peak


def make_figures(episodes, joint_names=None):
    """
    Return [(file name, matplotlib Figure)] of Figures 4-8 for ``episodes`` (name -> Episode).

    Every law has its fixed colour (:func:`law_color`); the legend sits below the panels.
    Figures 4-5: q and dq over the reference per joint.  Figures 6-7: the errors, linear
    (y-range after the start-up transient, :func:`transient_time`) beside log |e|.
    Figure 8: the torques, one panel per law and joint.  ``joint_names`` (the model's, one
    per joint) title the panels; without them a two-joint run keeps the paper arm's layout
    (:func:`paper_layout`).  The caller closes the figures.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    joint_titles(_joints(episodes), joint_names)  # a wrong count fails before any drawing
    t_skip = transient_time(episodes)
    out = []
    for filename, title, key, unit in FIGURES:
        if key in ('q', 'dq'):
            fig = _tracking_figure(plt, episodes, title, key, unit, joint_names)
        elif key in ('e1', 'e2'):
            fig = _error_figure(plt, episodes, title, key, unit, t_skip, joint_names)
        else:
            fig = _torque_figure(plt, episodes, title, unit, t_skip, joint_names)
        out.append((filename, fig))
    return out


def write_figures(outdir, episodes, joint_names=None):
    """Write the Figures 4-8 PNGs of :func:`make_figures` into ``outdir``; return the paths."""
    import matplotlib.pyplot as plt

    paths = []
    for filename, fig in make_figures(episodes, joint_names):
        path = os.path.join(outdir, filename)
        try:
            fig.savefig(path, dpi=110)
        finally:
            plt.close(fig)
        paths.append(path)
    return paths


def write_curve(path, x, ys, xlabel, ylabel, title, log=False):
    """
    Write a simple line plot as PNG; ``ys`` maps label to values.

    Integer x values get integer ticks; ``log``: logarithmic y-axis.  Legend outside, right.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(8, 4), layout='constrained')
    for label, y in ys.items():
        ax.plot(x, y, marker='o', markersize=3, label=label)
    if all(float(v).is_integer() for v in x):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if log:
        ax.set_yscale('log')
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.grid(True, which='minor', axis='y', alpha=0.1)
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: Markers of the joints in line plots by episode (joint j: MARKERS[j % len]).
MARKERS = ('o', 's', '^', 'v', 'D', 'P', 'X', '*')


def write_training_curve(path, curve, xlabel='episode',
                         title='DDPG-NNFTSMC learning curve', joint_names=None):
    """
    Write the training curve by episode: E_s (rad) and E_v (rad/s) per joint.

    ``joint_names`` label the joints (default 'joint 1', ...).

    ``curve`` is the list of per-episode metric dicts (eq. 34's ``rms_position`` and
    ``rms_velocity``); episode k is plotted at x = k (integer ticks).  Linear y-axes from 0,
    so that a change reads as its size (a 10 % change is 10 % of the height, not a decade
    of a log axis spanning 0.0041-0.0047); each panel's title gives the change from the
    first to the last episode in per cent.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ks = list(range(1, len(curve) + 1))
    n = len(curve[0]['rms_position']) if curve else 2
    names = joint_titles(n, joint_names)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4) if n <= 3 else (12, 5), layout='constrained')
    for ax, key, name, unit in ((axes[0], 'rms_position', 'E_s', 'rad'),
                                (axes[1], 'rms_velocity', 'E_v', 'rad/s')):
        changes = []
        for j, label in enumerate(names):
            values = [m[key][j] for m in curve]
            ax.plot(ks, values, marker=MARKERS[j % len(MARKERS)], markersize=4, label=label)
            if values and values[0]:
                changes.append(f'j{j + 1} {100.0 * (values[-1] / values[0] - 1.0):+.1f} %')
        ax.set_ylim(bottom=0.0)
        if len(ks) <= 20:
            ax.set_xticks(ks)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlim(0.5, len(ks) + 0.5)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f'{name}, RMS (eq. 34) [{unit}]')
        what = 'position' if key == 'rms_position' else 'velocity'
        change = (f'first -> last episode: {", ".join(changes)}' if len(changes) <= 3 else
                  'first -> last episode:\n' + ', '.join(changes))
        ax.set_title(f'{name}: RMS {what} error; {change}', fontsize=9 if n <= 3 else 8)
        ax.grid(True, alpha=0.3)
        ax.grid(True, which='minor', axis='y', alpha=0.1)
    fig.suptitle(title)
    _legend_outside(fig, axes[:1])
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _md_table(head, rows):
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    return '\n'.join(lines + ['| ' + ' | '.join(r) + ' |' for r in rows])


def paper_tables_md(results, paper=True):
    """
    Return the paper's Tables 4 (position) and 5 (velocity) with ours beside, markdown.

    ``paper=False`` (a scenario other than the paper's): our numbers only.
    """
    if not paper:
        return rms_table_md(results)
    out = []
    for key, title, unit in (('rms_position', 'Table 4: RMS position error (eq. 34)', 'rad'),
                             ('rms_velocity', 'Table 5: RMS velocity error (eq. 34)', 'rad/s')):
        rows = []
        for name, m in results.items():
            paper = PAPER_RESULTS.get(name, {}).get(key, [None, None])
            rows.append([law_label(name), _fmt(m[key][0]), _fmt(paper[0]),
                         _fmt(m[key][1]), _fmt(paper[1])])
        out.append(f'**{title}, {unit}**\n\n' + _md_table(
            ['controller', 'joint 1 ours', 'joint 1 paper', 'joint 2 ours', 'joint 2 paper'],
            rows))
    return '\n\n'.join(out)


def _columns(results, *names, key='rms_position'):
    """Return the header columns ``name`` + joint number for every joint of ``results``."""
    n = max((len(m[key]) for m in results.values()), default=2)
    return [name.format(j=j + 1) for name in names for j in range(n)]


def rms_table_md(results):
    """Return Tables 4 and 5 with our numbers only (markdown), for other scenarios."""
    rows = [[law_label(name)] + [_fmt(v) for v in m['rms_position']]
            + [_fmt(v) for v in m['rms_velocity']] for name, m in results.items()]
    return ('**Table 4 and Table 5, ours only: RMS position and velocity error (eq. 34). '
            "The paper's numbers are for its own scenario and do not apply here.**\n\n"
            + _md_table(['controller'] + _columns(results, 'E_s{j} rad', 'E_v{j} rad/s'),
                        rows))


def effort_table_md(results):
    """
    Return chattering (torque TV/s), peak torque, reaching times, last-20% error, energy.

    Markdown, one column per joint and quantity.  t_enter: first t with |s| < 0.01; t_stay:
    the t after which |s| stays below.
    """
    rows = []
    for name, m in results.items():
        rows.append([law_label(name)]
                    + [_fmt(v, 1) for v in m['torque_tv_per_s']]
                    + [_fmt(v, 1) for v in _pair(m, 'max_abs_torque')]
                    + [_fmt(v, 3) for v in m['reaching_time']]
                    + [_fmt(v, 3) for v in _pair(m, 'reaching_time_stays')]
                    + [_fmt(v) for v in m['max_abs_error_last_20pct']]
                    + [_fmt(v, 0) for v in m['control_energy']])
    return _md_table(['controller'] + _columns(
        results, 'TV{j} N m/s', 'peak tau{j} N m', 't_enter{j} s', 't_stay{j} s',
        'max abs e{j} last 20% rad', 'energy{j} N^2 m^2 s', key='torque_tv_per_s'), rows)


def learning_table_md(cases):
    """Return the 'what learning adds' table; ``cases`` maps a label to a metric dict."""
    rows = []
    for label, m in cases.items():
        rows.append([label] + [_fmt(v) for v in m['rms_position']]
                    + [_fmt(v) for v in m['rms_velocity']]
                    + [_fmt(v, 1) for v in m['torque_tv_per_s']])
    return _md_table(['case'] + _columns(cases, 'E_s{j} rad', 'E_v{j} rad/s', 'TV{j} N m/s'),
                     rows)
