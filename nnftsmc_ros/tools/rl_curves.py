"""
``rl_curves``: learning curves of the closed-loop RL stage over several seeds, as a PNG.

Reads the ``rl.log`` of checkpoints written by ``train --rl-steps N`` (one per seed) and plots
the held-out RMS position error E_s (validation arms of :func:`.rl.validation_metrics`, mean
over the joints, two or a URDF arm's n; never the benchmark scenarios) against environment
steps (ticks x arms) and against wall time, both counted from the start of the RL stage (its
first validation, the start actor, is at 0): the mean over seeds with the min-max spread over
every seed that has reached that x (to the end of the longest run), the way RL papers report
them::

    python -m nnftsmc_ros.tools.rl_curves --output doc/rl_curves.png runs/rl_seed*.npz

The figure's caption says what the curves show: the change of the mean from the start to the
end, and the held-out arms they are measured on (their number, length and initial errors:
from 0.4-1.2 rad off the reference, the reaching dominates the RMS, so E_s there is about 10x
that of the default scenario, which starts near the reference).  Prints per seed the first,
best and last held-out E_s and the wall time.
"""

import argparse
import json
import os
import sys
import textwrap

from nnftsmc_ros.learning.compensator import load_checkpoint
import numpy as np


def curve(metadata, joint=None):
    """
    Return (env_steps, wall_s, E_s, E_v) arrays of one run's RL log.

    Steps (ticks x arms) and wall time from the stage's first validation (the start actor):
    both start at 0.  E_s, E_v of ``joint`` (0-based), or the mean over the joints (None).
    """
    rl = metadata.get('rl') or {}
    n_envs = (metadata.get('config') or {}).get('n_envs', 64)
    rows = [e for e in rl.get('log', []) if 'validation' in e]
    ticks = np.array([e['tick'] for e in rows], dtype=float)
    wall = np.array([e['wall_s'] for e in rows], dtype=float)
    pick = (np.mean if joint is None else (lambda v: v[joint]))
    es = np.array([pick(e['validation']['E_s']) for e in rows])
    ev = np.array([pick(e['validation']['E_v']) for e in rows])
    if rows:
        ticks, wall = ticks - ticks[0], wall - wall[0]
    return ticks * n_envs, wall, es, ev


def load_run(path):
    """
    Return the metadata of one checkpoint, its RL log's wall times restored.

    A URDF arm's checkpoint keeps no clock (``train``): the RL log's wall times are in
    ``<checkpoint>.timing.json`` beside it (``rl_log_wall_s``), put back here if present.
    """
    _, meta = load_checkpoint(path)
    timing = os.path.splitext(path)[0] + '.timing.json'
    log = (meta.get('rl') or {}).get('log', [])
    if log and 'wall_s' not in log[0] and os.path.isfile(timing):
        with open(timing, encoding='utf-8') as f:
            walls = json.load(f).get('rl_log_wall_s') or []
        for entry, wall in zip(log, walls):
            if wall is not None:
                entry['wall_s'] = wall
    return meta


def on_grid(grid, runs, x, y):
    """
    Return each run's ``y`` interpolated on ``grid`` (rows), NaN outside the run's x range.

    ``x``, ``y``: index of the x and y arrays in each run tuple.
    """
    out = np.full((len(runs), len(grid)), np.nan)
    for i, run in enumerate(runs):
        inside = (grid >= run[x][0]) & (grid <= run[x][-1])
        out[i, inside] = np.interp(grid[inside], run[x], run[y])
    return out


def band(ax, grid, ys, label):
    """Draw the min-max over the runs present at each x and their mean; return the mean."""
    present = ~np.isnan(ys)
    keep = present.any(axis=0)
    grid, ys = grid[keep], ys[:, keep]
    low, high = np.nanmin(ys, axis=0), np.nanmax(ys, axis=0)
    mean = np.nanmean(ys, axis=0)
    ax.fill_between(grid, low, high, alpha=0.3, label='min-max over the seeds')
    ax.plot(grid, mean, label=label)
    ax.set_xlim(left=0.0)
    return mean


def caption(meta, runs, which, relative):
    """Return the figure's caption: the change of the mean, and the held-out arms."""
    config = (meta.get('rl') or {}).get('config') or {}
    first = np.mean([r[3][0] for r in runs])
    last = np.mean([r[3][-1] for r in runs])
    worse = sum(r[3][-1] > r[3][0] for r in runs)
    unit = '' if relative else ' rad'
    text = (f'{which}: mean held-out E_s {first:.3g}{unit} at the start -> {last:.3g}{unit} at '
            f'the end ({last / first:.2f}x; worse at the end in {worse} of {len(runs)} '
            'seeds).')
    arms, secs = config.get('validation_arms'), config.get('validation_s')
    error = config.get('initial_error')
    if arms and secs and error:
        arm = f' of {meta["robot"]}' if meta.get('robot') else ''
        text += (f' Held-out arms: {arms} randomised arms{arm}, {secs:g} s each, starting '
                 f'{error[0]:g}-{error[1]:g} rad off the reference')
        # The paper arm's measured ratio (doc/ddpg.md); not measured for a URDF arm.
        text += ('.' if arm else ', so the reaching dominates the RMS (E_s ~10x the default '
                 "scenario's, which starts near it).")
    return text


def main(argv=None):
    """Plot the curves; return 0 (2 if no checkpoint has an RL log)."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='rl_curves', description=__doc__.split('\n\n')[0].strip())
    p.formatter_class = HelpFormatter
    p.add_argument('checkpoints', nargs='+', help='checkpoints of train --rl-steps (one a seed)')
    p.add_argument('--output', default=os.path.join('runs', 'rl_curves.png'))
    p.add_argument('--title', default='closed-loop RL stage')
    p.add_argument('--joint', type=int, default=None,
                   help='plot one joint, 1-based (default: the mean over the joints)')
    p.add_argument('--relative', action='store_true',
                   help='plot E_s / E_s of the starting actor (runs whose validation arms differ)')
    p.add_argument('--caption', default='',
                   help='a sentence added to the caption (e.g. why the curves go where they go)')
    args = p.parse_args(argv)
    if args.joint is not None and args.joint < 1:
        p.error(f'argument --joint: a joint number >= 1, got {args.joint}')
    runs = []
    meta0 = None
    for path in args.checkpoints:
        meta = load_run(path)
        rows = [e for e in (meta.get('rl') or {}).get('log', []) if 'validation' in e]
        if rows and args.joint is not None and args.joint > len(rows[0]['validation']['E_s']):
            p.error(f'argument --joint: {path} has {len(rows[0]["validation"]["E_s"])} '
                    f'joints, not {args.joint}')
        steps, wall, es, ev = curve(meta, None if args.joint is None else args.joint - 1)
        if steps.size:
            if args.relative:
                es = es / es[0]
            runs.append((path, steps, wall, es, ev))
            meta0 = meta0 or meta
            print(f'{path}: E_s first {es[0]:.4f}, best {es.min():.4f}, last {es[-1]:.4f} '
                  f'{"(relative)" if args.relative else "rad"}; '
                  f'{steps[-1]:.0f} env steps, {wall[-1]:.0f} s')
    if not runs:
        print('rl_curves: no RL log in the checkpoints given', file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.0))
    which = 'mean of joints' if args.joint is None else f'joint {args.joint}'
    ylabel = (f'held-out E_s / start, {which}' if args.relative
              else f'held-out E_s, {which} (rad)')
    ax = axes[0]
    grid = np.unique(np.concatenate([r[1] for r in runs]))
    band(ax, grid, on_grid(grid, runs, 1, 3), f'mean of {len(runs)} seeds')
    ax.set_xlabel('environment steps of the RL stage (ticks x arms)')
    ax.set_ylabel(ylabel)
    ax.set_yscale('linear' if args.relative else 'log')
    ax.legend()
    ax = axes[1]
    for r in runs:
        ax.plot(r[2], r[3], color='0.7', linewidth=0.7)
    wgrid = np.linspace(0.0, max(r[2][-1] for r in runs), 200)
    band(ax, wgrid, on_grid(wgrid, runs, 2, 3), 'mean of the seeds running (thin: each)')
    ax.set_xlabel('wall time of the RL stage (s, this 2-core machine, shared)')
    ax.set_yscale('linear' if args.relative else 'log')
    ax.legend()
    text = caption(meta0, runs, which, args.relative) + (
        f' {args.caption}' if args.caption else '')
    wrapped = textwrap.wrap(text, 150)
    fig.text(0.01, 0.01, '\n'.join(wrapped), fontsize=8, va='bottom')
    print(text)
    fig.suptitle(args.title)
    fig.tight_layout(rect=(0, min(0.4, 0.035 + 0.045 * len(wrapped)), 1, 1))
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    fig.savefig(args.output, dpi=110)
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
