"""
``rl_eval``: DDPG-NNFTSMC against TDE-NNFTSMC (its non-learned expert) and the other laws.

Runs every law headless (the benchmark's loop) on the default scenario and on the scenario
files given (default: ``test/data/unseen/*.yaml``, the scenarios never trained on), prints
per scenario and law the RMS position error E_s (rad), velocity error E_v (rad/s), torque
total variation TV (N m/s), max |tau| (N m) and the settling time (s: from then on |e| < 0.01
rad) per joint, then the goal checks of issue 9 over the unseen set::

    python -m nnftsmc_ros.tools.rl_eval [--checkpoint PATH] [--json FILE] [SCENARIO.yaml ...]

Goals (learned = ddpg_nnftsmc with the checkpoint, expert = tde_nnftsmc):

- mean E_s (over scenarios and joints) of learned >= 25 % below the expert's;
- no scenario and joint where learned E_s is > 5 % above the expert's;
- mean E_v of learned <= 10 % above the expert's; mean TV <= 10 % above;
- on every scenario and joint, learned E_s below every other law's;
- on every scenario with a joint >= 0.95 rad off the reference at t = 0 and a torque limit:
  that joint settles (|e| < 0.01 rad from then on) within 0.5 s.

Pure RL on a URDF arm (issue 22 section 4, ``doc/rl_n_joints.md``): ``--robot R --pure CK ...``
runs DDPG-NNFTSMC 10 s headless on ``R``'s default scenario (as ``arm_goals`` does) with each
checkpoint (one per seed), with the arm's shipped checkpoint and with a = 0 (the ddpg law's
gains, no compensator: what the compensator has to beat), prints the mean E_s over joints of
each and checks the goal "the median over the seeds within 2x the shipped checkpoint's"::

    python -m nnftsmc_ros.tools.rl_eval --robot panda --pure runs/purerl_panda_seed*.npz
"""

import argparse
import glob
import os
import statistics
import sys

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import Compensator, default_checkpoint_path, load_checkpoint
from nnftsmc_ros.reporting.report import write_json
import numpy as np

LEARNED, EXPERT = 'ddpg_nnftsmc', 'tde_nnftsmc'
#: |e| below which a joint counts as settled, rad.
SETTLE_BAND = 0.01


def settling_time(t, e, band=SETTLE_BAND):
    """Return the first time (s) from which |e| < band for good (None: never, nan: empty)."""
    e = np.abs(np.asarray(e))
    if e.size == 0:
        return float('nan')
    outside = np.flatnonzero(e >= band)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] + 1 >= e.size:
        return None
    return float(t[outside[-1] + 1])


def run_law(scenario, name, weights=None):
    """Return the metrics of one law on a scenario, with settling time and max |tau|."""
    law = build_law(scenario, name)
    if name == LEARNED and weights is not None:
        law.set_compensator(Compensator(weights, law.nominal, scenario.dt))
    ep = run_episode(scenario, law)
    m = ep.metrics()
    e = ep.q - ep.qd
    return {'rms_position': m['rms_position'], 'rms_velocity': m['rms_velocity'],
            'torque_tv_per_s': m['torque_tv_per_s'],
            'max_abs_tau': np.abs(ep.tau).max(axis=0).tolist(),
            'settle_s': [settling_time(ep.t, e[:, j]) for j in range(e.shape[1])],
            'diverged_at': m['diverged_at']}


def initial_error(scenario):
    """Return |q(0) - q_d(0)| per joint, rad."""
    qd, _, _ = scenario.reference.sample(0.0)
    return [abs(scenario.position[j] - qd[j]) for j in range(len(qd))]


#: Largest median mean-E_s of the pure-RL seeds over the shipped checkpoint's (issue 22, 4).
PURE_MARGIN = 2.0


def pure_rl_goal(robot, checkpoints, steps=None):
    """
    Return the pure-RL goal of ``robot``'s default scenario: a dict of mean E_s (rad) per run.

    ``checkpoints``: the pure-RL runs (one per seed).  Keys: ``runs`` {path: mean E_s over
    joints}, ``per_joint`` {path: E_s per joint}, ``median``, ``shipped`` (the arm's shipped
    checkpoint), ``a_zero`` (the ddpg law without a compensator), ``ratio`` (median /
    shipped) and ``met`` (ratio <= :data:`PURE_MARGIN`).  ``steps``: shorter episodes (tests).
    """
    from nnftsmc_ros.tools.arm_goals import run_law as arm_law, scenario_paths
    scenario = load_scenario(scenario_paths(robot)[0])
    shipped = default_checkpoint_path(robot)
    if shipped is None:
        raise ValueError(f'no shipped checkpoint for {robot!r} to compare with')
    per_joint = {path: arm_law(scenario, LEARNED, path, steps)['rms_position']
                 for path in dict.fromkeys([shipped, None] + list(checkpoints))}
    mean = {path: float(np.mean(es)) for path, es in per_joint.items()}
    runs = {path: mean[path] for path in checkpoints}
    median = float(statistics.median(runs.values()))
    ratio = median / mean[shipped]
    return {'scenario': scenario.name, 'runs': runs,
            'per_joint': {str(k): v for k, v in per_joint.items()}, 'median': median,
            'shipped': mean[shipped], 'shipped_path': shipped, 'a_zero': mean[None],
            'ratio': ratio, 'met': bool(ratio <= PURE_MARGIN)}


def print_pure_rl(goal):
    """Print :func:`pure_rl_goal`'s result: one line per run, then the goal line."""
    print(f'{goal["scenario"]}: mean E_s over joints, rad (DDPG-NNFTSMC, 10 s headless)')
    print(f'  {"a = 0 (no compensator)":<48} {goal["a_zero"]:.5f}')
    print(f'  {"shipped " + os.path.basename(goal["shipped_path"]):<48} {goal["shipped"]:.5f}')
    for path, es in goal['runs'].items():
        print(f'  {path:<48} {es:.5f}')
    print(f'[{"met" if goal["met"] else "MISSED"}] pure RL median {goal["median"]:.5f} rad = '
          f'{goal["ratio"]:.2f} x the shipped checkpoint (goal <= {PURE_MARGIN:g} x; a = 0: '
          f'{goal["a_zero"] / goal["shipped"]:.2f} x)')


def goal_checks(rows, scenarios):
    """Return the list of (goal, passed, detail) over the unseen ``rows`` {scenario: {law: m}}."""
    names = list(rows)
    es = {law: np.array([rows[s][law]['rms_position'] for s in names])
          for law in rows[names[0]]}
    ev = {law: np.array([rows[s][law]['rms_velocity'] for s in names]) for law in es}
    tv = {law: np.array([rows[s][law]['torque_tv_per_s'] for s in names]) for law in es}
    out = []
    red = 1.0 - es[LEARNED].mean() / es[EXPERT].mean()
    out.append(('mean E_s >= 25 % below tde_nnftsmc', red >= 0.25,
                f'{es[LEARNED].mean():.4f} vs {es[EXPERT].mean():.4f} rad '
                f'({-100 * red:+.1f} %)'))
    ratio = es[LEARNED] / es[EXPERT]
    worse = [f'{names[i]} j{j + 1} {100 * (ratio[i, j] - 1):+.1f} %'
             for i, j in zip(*np.nonzero(ratio > 1.05))]
    detail = f'worst {100 * (ratio.max() - 1):+.1f} %'
    if worse:
        detail += ': ' + ', '.join(worse)
    out.append(('no scenario/joint E_s > 5 % worse than tde_nnftsmc', not worse, detail))
    r_v = ev[LEARNED].mean() / ev[EXPERT].mean() - 1.0
    out.append(('mean E_v <= 10 % worse than tde_nnftsmc', r_v <= 0.10,
                f'{ev[LEARNED].mean():.4f} vs {ev[EXPERT].mean():.4f} rad/s '
                f'({100 * r_v:+.1f} %)'))
    r_tv = tv[LEARNED].mean() / tv[EXPERT].mean() - 1.0
    out.append(('mean TV <= 10 % higher than tde_nnftsmc', r_tv <= 0.10,
                f'{tv[LEARNED].mean():.1f} vs {tv[EXPERT].mean():.1f} N m/s '
                f'({100 * r_tv:+.1f} %)'))
    others = [law for law in es if law != LEARNED]
    best_other = np.min([es[law] for law in others], axis=0)
    lose = [f'{names[i]} j{j + 1}' for i, j in zip(*np.nonzero(es[LEARNED] >= best_other))]
    out.append(('E_s below every other law, every scenario and joint', not lose,
                f'{len(lose)} of {es[LEARNED].size} lost' + (': ' + ', '.join(lose)
                                                             if lose else '')))
    far = []
    for s in names:
        sc = scenarios[s]
        for j, e0 in enumerate(initial_error(sc)):
            if e0 >= 0.95 and sc.torque_limit is not None:
                m = rows[s][LEARNED]
                far.append((s, j, e0, m['settle_s'][j], m['max_abs_tau'][j]))
    ok = bool(far) and all(f[3] is not None and f[3] <= 0.5 for f in far)
    detail = '; '.join(f'{s} j{j + 1} (e0 {e0:.2f} rad): settled at '
                       f'{"never" if ts is None else f"{ts:.3f} s"}, max |tau| {mt:.0f} N m'
                       for s, j, e0, ts, mt in far) or 'no scenario starts >= 0.95 rad off'
    out.append(('from ~1 rad off: |e| < 0.01 rad within 0.5 s (torque limit)', ok, detail))
    return out


def main(argv=None):
    """Print the tables and the goal checks; return 0."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='rl_eval', description=__doc__.split('\n\n')[0].strip())
    p.formatter_class = HelpFormatter
    p.add_argument('scenarios', nargs='*',
                   help='unseen scenario YAML files (default: test/data/unseen/*.yaml)')
    p.add_argument('--checkpoint', default=None, help='default: the shipped checkpoint')
    p.add_argument('--json', default=None, help='also write the numbers to this file')
    p.add_argument('--robot', default=None, help='with --pure: the URDF arm (ur5, panda)')
    p.add_argument('--pure', nargs='+', default=None, metavar='CHECKPOINT',
                   help="pure-RL checkpoints (one per seed): mean E_s on the robot's default "
                   'scenario vs its shipped checkpoint and a = 0, median within 2x')
    args = p.parse_args(argv)
    if (args.pure is None) != (args.robot is None):
        p.error('--pure and --robot go together')
    if args.pure is not None:
        goal = pure_rl_goal(args.robot, args.pure)
        print_pure_rl(goal)
        if args.json:
            write_json(args.json, goal, indent=1)
        return 0 if goal['met'] else 1
    files = args.scenarios or sorted(glob.glob(os.path.join('test', 'data', 'unseen',
                                                            '*.yaml')))
    if not files:
        p.error('no scenario files (run from the repository or name them)')
    path = args.checkpoint or default_checkpoint_path()
    weights, _ = load_checkpoint(path)
    print(f'checkpoint {path} (weights version {weights.version})')
    laws = list(LAW_NAMES)
    out = {'checkpoint': path, 'default': {}, 'unseen': {}}
    scenarios = {}
    for k, sc_path in enumerate([None] + files):
        sc = load_scenario(sc_path)
        e0 = initial_error(sc)
        print(f'\n{sc.name}  (initial error {e0[0]:.2f} / {e0[1]:.2f} rad, torque limit '
              f'{sc.torque_limit if sc.torque_limit is not None else "plant default"})')
        print(f'  {"law":<13} {"E_s1":>7} {"E_s2":>7} {"E_v1":>7} {"E_v2":>7} {"TV1":>6} '
              f'{"TV2":>6} {"max|tau|":>11} {"settle s":>13}')
        rows = {}
        for law in laws:
            m = run_law(sc, law, weights)
            rows[law] = m
            e, v, tv, mt = (m['rms_position'], m['rms_velocity'], m['torque_tv_per_s'],
                            m['max_abs_tau'])
            st = ' '.join('never' if x is None else f'{x:.3f}' for x in m['settle_s'])
            print(f'  {law:<13} {e[0]:7.4f} {e[1]:7.4f} {v[0]:7.4f} {v[1]:7.4f} '
                  f'{tv[0]:6.0f} {tv[1]:6.0f} {mt[0]:5.0f} {mt[1]:5.0f} {st:>13}')
        if k == 0:
            out['default'] = {sc.name: rows}
        else:
            out['unseen'][sc.name] = rows
            scenarios[sc.name] = sc
    checks = goal_checks(out['unseen'], scenarios)
    print(f'\ngoals over the {len(files)} unseen scenarios ({LEARNED} vs {EXPERT}):')
    for goal, ok, detail in checks:
        print(f'  [{"met" if ok else "MISSED"}] {goal}: {detail}')
    out['goals'] = [{'goal': g, 'met': bool(ok), 'detail': d} for g, ok, d in checks]
    if args.json:
        write_json(args.json, out, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
