"""
Results, tables and figures in the manner of the paper's Tables 4-5 and Figures 4-8.

Used by the benchmark, the demo and the report; imports no rclpy.  Figures are written with
matplotlib's Agg backend (no display needed).
"""

import json
import math
import os


#: The paper's Tables 4 and 5 (RMS over its unstated scenario): E_s1, E_s2 (rad),
#: E_v1, E_v2 (rad/s).  NNFTSMC alone is not tabulated in the paper.
PAPER_RESULTS = {
    'tsmc': {'rms_position': [0.6083, 0.3986], 'rms_velocity': [3.1022, 2.0766]},
    'ntsmc': {'rms_position': [0.6449, 0.4288], 'rms_velocity': [3.9493, 2.6833]},
    'rbf_smc': {'rms_position': [0.4459, 0.1151], 'rms_velocity': [3.5170, 0.9385]},
    'ddpg_nnftsmc': {'rms_position': [0.0690, 0.0757], 'rms_velocity': [0.5416, 0.4756]},
}

LABELS = {'tsmc': 'TSMC', 'ntsmc': 'NTSMC', 'rbf_smc': 'RBF-SMC', 'nnftsmc': 'NNFTSMC',
          'ddpg_nnftsmc': 'DDPG-NNFTSMC', 'tde_nnftsmc': 'TDE-NNFTSMC'}

#: Figure file names (paper's Figures 4-8) and what each plots.
FIGURES = (
    ('fig4_positions.png', 'Trajectory tracking positions', 'q', 'rad'),
    ('fig5_speeds.png', 'Trajectory tracking speeds', 'dq', 'rad/s'),
    ('fig6_position_errors.png', 'Position tracking errors', 'e1', 'rad'),
    ('fig7_speed_errors.png', 'Speed tracking errors', 'e2', 'rad/s'),
    ('fig8_torques.png', 'Control input signals', 'tau', 'N m'),
)


def _fmt(value, digits=4):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if abs(value) >= 1000:
        return f'{value:.0f}'
    return f'{value:.{digits}f}'


def results_table(results):
    """
    Return Tables 4 and 5 with ours beside the paper's, plus chattering and timing.

    ``results`` maps controller name to the metric dict of :meth:`Episode.metrics`.
    """
    head = ['controller', 'E_s1 ours', 'E_s1 paper', 'E_s2 ours', 'E_s2 paper',
            'E_v1 ours', 'E_v1 paper', 'E_v2 ours', 'E_v2 paper', 'TV1 N m/s', 'TV2 N m/s',
            't_reach1 s', 't_reach2 s', 'p99 us', 'ticks/s']
    rows = []
    for name, m in results.items():
        paper = PAPER_RESULTS.get(name, {})
        pp = paper.get('rms_position', [None, None])
        pv = paper.get('rms_velocity', [None, None])
        rows.append([LABELS.get(name, name),
                     _fmt(m['rms_position'][0]), _fmt(pp[0]),
                     _fmt(m['rms_position'][1]), _fmt(pp[1]),
                     _fmt(m['rms_velocity'][0]), _fmt(pv[0]),
                     _fmt(m['rms_velocity'][1]), _fmt(pv[1]),
                     _fmt(m['torque_tv_per_s'][0], 1), _fmt(m['torque_tv_per_s'][1], 1),
                     _fmt(m['reaching_time'][0], 3), _fmt(m['reaching_time'][1], 3),
                     _fmt(m.get('compute_us_p99'), 1),
                     _fmt(m.get('ticks_per_second'), 0)])
    widths = [max(len(head[i]), *(len(r[i]) for r in rows)) for i in range(len(head))]
    fmt = '  '.join('{:>%d}' % w for w in widths)
    return '\n'.join([fmt.format(*head)] + [fmt.format(*r) for r in rows])


def write_results(path, scenario_name, results, extra=None):
    """Write ``results.json`` in the benchmark schema."""
    doc = {'scenario': scenario_name, 'controllers': results}
    if extra:
        doc.update(extra)
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(doc, f, indent=2, allow_nan=False)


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


def write_figures(outdir, episodes):
    """Write the Figures 4-8 PNGs (one panel per joint, every controller); return paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    for filename, title, key, unit in FIGURES:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for j, ax in enumerate(axes):
            ref_drawn = False
            for name, ep in episodes.items():
                y, ref = _series(ep, key)
                ax.plot(ep.t, y[:, j], label=LABELS.get(name, name), linewidth=0.8)
                if ref is not None and not ref_drawn:
                    ax.plot(ep.t, ref[:, j], 'k--', label='reference', linewidth=1.0)
                    ref_drawn = True
            ax.set_ylabel(f'joint {j + 1} [{unit}]')
            ax.grid(True, alpha=0.3)
        axes[0].set_title(title)
        axes[-1].set_xlabel('t [s]')
        axes[0].legend(loc='upper right', fontsize=7, ncol=3)
        fig.tight_layout()
        path = os.path.join(outdir, filename)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def write_curve(path, x, ys, xlabel, ylabel, title):
    """Write a simple line plot (e.g. a training curve) as PNG; ``ys`` maps label to values."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for label, y in ys.items():
        ax.plot(x, y, marker='o', markersize=3, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _md_table(head, rows):
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    return '\n'.join(lines + ['| ' + ' | '.join(r) + ' |' for r in rows])


def paper_tables_md(results):
    """Return the paper's Tables 4 (position) and 5 (velocity) with ours beside, markdown."""
    out = []
    for key, title, unit in (('rms_position', 'Table 4: RMS position error (eq. 34)', 'rad'),
                             ('rms_velocity', 'Table 5: RMS velocity error (eq. 34)', 'rad/s')):
        rows = []
        for name, m in results.items():
            paper = PAPER_RESULTS.get(name, {}).get(key, [None, None])
            rows.append([LABELS.get(name, name), _fmt(m[key][0]), _fmt(paper[0]),
                         _fmt(m[key][1]), _fmt(paper[1])])
        out.append(f'**{title}, {unit}**\n\n' + _md_table(
            ['controller', 'joint 1 ours', 'joint 1 paper', 'joint 2 ours', 'joint 2 paper'],
            rows))
    return '\n\n'.join(out)


def effort_table_md(results):
    """Return chattering (torque TV/s), reaching time, last-20% error, energy, markdown."""
    rows = []
    for name, m in results.items():
        rows.append([LABELS.get(name, name)]
                    + [_fmt(v, 1) for v in m['torque_tv_per_s']]
                    + [_fmt(v, 3) for v in m['reaching_time']]
                    + [_fmt(v) for v in m['max_abs_error_last_20pct']]
                    + [_fmt(v, 0) for v in m['control_energy']])
    return _md_table(['controller', 'TV1 N m/s', 'TV2 N m/s', 't_reach1 s', 't_reach2 s',
                      'max abs e1 last 20% rad', 'max abs e2 last 20% rad',
                      'energy1 N^2 m^2 s', 'energy2 N^2 m^2 s'], rows)


def learning_table_md(cases):
    """Return the 'what learning adds' table; ``cases`` maps a label to a metric dict."""
    rows = []
    for label, m in cases.items():
        rows.append([label] + [_fmt(v) for v in m['rms_position']]
                    + [_fmt(v) for v in m['rms_velocity']]
                    + [_fmt(v, 1) for v in m['torque_tv_per_s']])
    return _md_table(['case', 'E_s1 rad', 'E_s2 rad', 'E_v1 rad/s', 'E_v2 rad/s',
                      'TV1 N m/s', 'TV2 N m/s'], rows)
