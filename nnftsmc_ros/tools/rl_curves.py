"""
``rl_curves``: learning curves of the closed-loop RL stage over several seeds, as a PNG.

Reads the ``rl.log`` of checkpoints written by ``train --rl-steps N`` (one per seed) and plots
the held-out RMS position error E_s (validation arms of :func:`.rl.validation_metrics`, mean of
both joints; never the benchmark scenarios) against environment steps (ticks x arms) and
against wall time: the mean over seeds with the min-max spread, the way RL papers report
them::

    python -m nnftsmc_ros.tools.rl_curves --output doc/rl_curves.png runs/rl_seed*.npz

Prints per seed the first, best and last held-out E_s and the wall time.
"""

import argparse
import sys

from nnftsmc_ros.learning.compensator import load_checkpoint
import numpy as np


def curve(metadata, joint=None):
    """
    Return (env_steps, wall_s, E_s, E_v) arrays of one run's RL log.

    E_s, E_v of ``joint`` (0 or 1), or the mean of both joints (None).
    """
    rl = metadata.get('rl') or {}
    n_envs = (metadata.get('config') or {}).get('n_envs', 64)
    rows = [e for e in rl.get('log', []) if 'validation' in e]
    ticks = np.array([e['tick'] for e in rows], dtype=float)
    wall = np.array([e['wall_s'] for e in rows], dtype=float)
    pick = (np.mean if joint is None else (lambda v: v[joint]))
    es = np.array([pick(e['validation']['E_s']) for e in rows])
    ev = np.array([pick(e['validation']['E_v']) for e in rows])
    return ticks * n_envs, wall, es, ev


def main(argv=None):
    """Plot the curves; return 0 (2 if no checkpoint has an RL log)."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='rl_curves', description=__doc__.split('\n\n')[0].strip())
    p.formatter_class = HelpFormatter
    p.add_argument('checkpoints', nargs='+', help='checkpoints of train --rl-steps (one a seed)')
    p.add_argument('--output', default='rl_curves.png')
    p.add_argument('--title', default='closed-loop RL stage')
    p.add_argument('--joint', type=int, choices=(1, 2), default=None,
                   help='plot one joint (default: the mean of both)')
    p.add_argument('--relative', action='store_true',
                   help='plot E_s / E_s of the starting actor (runs whose validation arms differ)')
    args = p.parse_args(argv)
    runs = []
    for path in args.checkpoints:
        _, meta = load_checkpoint(path)
        steps, wall, es, ev = curve(meta, None if args.joint is None else args.joint - 1)
        if steps.size:
            if args.relative:
                es = es / es[0]
            runs.append((path, steps, wall, es, ev))
            print(f'{path}: E_s first {es[0]:.4f}, best {es.min():.4f}, last {es[-1]:.4f} '
                  f'{"(relative)" if args.relative else "rad"}; '
                  f'{steps[-1]:.0f} env steps, {wall[-1]:.0f} s')
    if not runs:
        print('rl_curves: no RL log in the checkpoints given', file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    grid = np.unique(np.concatenate([r[1] for r in runs]))
    ys = np.array([np.interp(grid, r[1], r[3]) for r in runs])
    ax = axes[0]
    ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), alpha=0.3, label='min-max')
    ax.plot(grid, ys.mean(axis=0), label=f'mean of {len(runs)} seeds')
    ax.set_xlabel('environment steps (ticks x arms)')
    which = 'mean of joints' if args.joint is None else f'joint {args.joint}'
    ax.set_ylabel(f'held-out E_s / start, {which}' if args.relative
                  else f'held-out E_s, {which} (rad)')
    ax.set_yscale('linear' if args.relative else 'log')
    ax.legend()
    ax = axes[1]
    wmax = min(r[2][-1] for r in runs)
    wgrid = np.linspace(max(r[2][0] for r in runs), wmax, 100)
    wy = np.array([np.interp(wgrid, r[2], r[3]) for r in runs])
    for r in runs:
        ax.plot(r[2], r[3], color='0.7', linewidth=0.7)
    ax.fill_between(wgrid, wy.min(axis=0), wy.max(axis=0), alpha=0.3)
    ax.plot(wgrid, wy.mean(axis=0), label='mean (thin: each seed)')
    ax.set_xlabel('wall time (s, this 2-core machine, shared)')
    ax.set_yscale('linear' if args.relative else 'log')
    ax.legend()
    fig.suptitle(args.title)
    fig.tight_layout()
    fig.savefig(args.output, dpi=110)
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
