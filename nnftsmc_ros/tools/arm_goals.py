"""
The accuracy goals of issue 22 (section 4) on a URDF arm, checked headless: PASS / FAIL.

Runs the six laws (``control.simulate``: the core ``benchmark`` runs) on the arm's default
scenario ``config/scenarios/<robot>_default.yaml`` and on every held-out scenario
``test/data/unseen_<robot>/*.yaml``, DDPG-NNFTSMC with the arm's checkpoint
(``checkpoints/ddpg_compensator_<robot>.npz`` unless ``--checkpoint``), and checks per
scenario, on every joint j (E_s = RMS position error, rad; TV = torque total variation, N m/s):

1. ``below_laws``: E_s(DDPG)_j < E_s_j of TSMC, NTSMC, RBF-SMC and NNFTSMC;
2. ``tenth_nnftsmc`` (default scenario only): E_s(DDPG)_j <= E_s(NNFTSMC)_j / 10;
3. ``near_tde``: E_s(DDPG)_j <= 1.05 E_s(TDE-NNFTSMC)_j;
4. ``tv_tenth``: TV(DDPG)_j <= TV(NNFTSMC)_j / 10;
5. ``finite``: every DDPG-NNFTSMC metric finite, no divergence.

Beside criterion 4, not a check: the arm's total TV ratio sum_j TV(DDPG)_j / sum_j
TV(NNFTSMC)_j (:func:`total_tv_ratio`; the per-joint form asks a wrist on which NNFTSMC
hardly chatters for 2-4 N m/s, doc/n_joints_training.md "The wrist TV"), printed as an
``info`` line per scenario and counted (<= 1/10) on the last line.

Prints one table per scenario (E_s per joint and the largest TV of each law) and a PASS / FAIL
line per criterion naming the worst joint; exit status 1 if any criterion fails::

    python -m nnftsmc_ros.tools.arm_goals --robot panda [--json OUT.json]

The five other laws do not depend on the checkpoint: ``--baseline OUT.json`` (an earlier
``--json`` of the same robot and ``--steps``) takes their metrics from there and runs only
DDPG-NNFTSMC.  ``--render A.json B.json ...`` runs nothing: it merges earlier ``--json``
reports of one robot (e.g. ``--only`` groups run in parallel) and prints the Markdown table
of ``doc/n_joints_training.md`` ("Results") with the PASS counts per criterion.
"""

import argparse
import glob
import json
import math
import os
import sys

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_compensator
from nnftsmc_ros.package_files import find_shipped_file
import numpy as np

#: The laws DDPG-NNFTSMC must beat on every joint (criterion 1).
BEATEN = ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc')
#: Largest E_s(DDPG) / E_s(TDE-NNFTSMC) per joint (criterion 3).
TDE_MARGIN = 1.05
#: E_s(DDPG) / E_s(NNFTSMC) on the default scenario and TV(DDPG) / TV(NNFTSMC) (2, 4).
TENTH = 0.1
LEARNED = 'ddpg_nnftsmc'


def scenario_paths(robot):
    """Return [default scenario, held-out scenarios...] of ``robot`` (paths; the default first)."""
    default = find_shipped_file('config', 'scenarios', f'{robot}_default.yaml')
    if default is None:
        raise ValueError(f'no shipped default scenario for {robot!r} '
                         f'(config/scenarios/{robot}_default.yaml)')
    folder = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(default))), 'test',
                          'data', f'unseen_{robot}')
    return [default] + sorted(glob.glob(os.path.join(folder, '*.yaml')))


def run_law(scenario, name, checkpoint=None, steps=None):
    """Return the metrics of law ``name`` on ``scenario`` (DDPG-NNFTSMC: with ``checkpoint``)."""
    comp = None
    if name == LEARNED and checkpoint:
        comp = load_compensator(checkpoint, robot=scenario.robot.name)
    law = build_law(scenario, name, compensator=comp)
    m = run_episode(scenario, law, steps=steps).metrics()
    keys = ('rms_position', 'rms_velocity', 'torque_tv_per_s', 'diverged_at')
    return {k: m[k] for k in keys}


def _finite(m):
    values = [v for k in ('rms_position', 'rms_velocity', 'torque_tv_per_s') for v in m[k]]
    return m['diverged_at'] is None and all(math.isfinite(v) for v in values)


def check(results, default):
    """
    Return [(criterion, passed, detail)] of one scenario's ``results`` {law: metrics}.

    ``default``: the scenario is the arm's default (criterion 2 applies).
    """
    d = results[LEARNED]
    es = np.asarray(d['rms_position'])
    tv = np.asarray(d['torque_tv_per_s'])
    out = []
    worst = np.min([np.asarray(results[n]['rms_position']) for n in BEATEN], axis=0)
    ratio = es / worst
    j = int(np.argmax(ratio))
    out.append(('below_laws', bool(np.all(es < worst)),
                f'worst joint {j + 1}: {es[j]:.3g} vs best of the four {worst[j]:.3g}'))
    nn = np.asarray(results['nnftsmc']['rms_position'])
    if default:
        ratio = es / nn
        j = int(np.argmax(ratio))
        out.append(('tenth_nnftsmc', bool(np.all(es <= TENTH * nn)),
                    f'worst joint {j + 1}: {es[j]:.3g} = {ratio[j]:.3f} x NNFTSMC {nn[j]:.3g}'))
    tde = np.asarray(results['tde_nnftsmc']['rms_position'])
    ratio = es / tde
    j = int(np.argmax(ratio))
    out.append(('near_tde', bool(np.all(es <= TDE_MARGIN * tde)),
                f'worst joint {j + 1}: {es[j]:.3g} = {ratio[j]:.3f} x TDE {tde[j]:.3g}'))
    tv_nn = np.asarray(results['nnftsmc']['torque_tv_per_s'])
    ratio = tv / tv_nn
    j = int(np.argmax(ratio))
    out.append(('tv_tenth', bool(np.all(tv <= TENTH * tv_nn)),
                f'worst joint {j + 1}: {tv[j]:.4g} = {ratio[j]:.3f} x NNFTSMC {tv_nn[j]:.4g}'))
    out.append(('finite', _finite(d), 'diverged at %s' % d['diverged_at']
                if d['diverged_at'] is not None else 'all metrics finite'))
    return out


def total_tv_ratio(results):
    """Return sum_j TV(DDPG-NNFTSMC)_j / sum_j TV(NNFTSMC)_j of one scenario (N m/s / N m/s)."""
    return (float(np.sum(results[LEARNED]['torque_tv_per_s']))
            / float(np.sum(results['nnftsmc']['torque_tv_per_s'])))


def table(results, n):
    """Return the text table of one scenario: E_s per joint and max TV per law."""
    head = '%13s ' % 'law' + ' '.join('%8s' % f'E_s{j + 1}' for j in range(n))
    lines = [head + ' %9s' % 'max TV']
    for name in LAW_NAMES:
        m = results[name]
        lines.append(f'{name:>13s} ' + ' '.join(f'{v:8.2e}' for v in m['rms_position'])
                     + f' {max(m["torque_tv_per_s"]):9.4g}')
    return '\n'.join(lines)


def _cell(ok, j, value, ratio=False):
    text = f'j{j + 1}: ' + (f'{value:.3f} x' if ratio else f'{value:.3g}')
    return f'PASS {text}' if ok else f'**FAIL** {text}'


def markdown(report):
    """Return the Markdown table (one row per scenario) and the PASS counts of a report."""
    robot = report['robot']
    n = None
    rows, counts, totals, total_tv = [], {}, {}, 0
    for name, entry in report['scenarios'].items():
        r = entry['results']
        total_tv += total_tv_ratio(r) <= TENTH
        d = np.asarray(r[LEARNED]['rms_position'])
        tde = np.asarray(r['tde_nnftsmc']['rms_position'])
        n = d.size
        checks = {c[0]: c[1] for c in entry['checks']}
        for crit, ok in checks.items():
            counts[crit] = counts.get(crit, 0) + bool(ok)
            totals[crit] = totals.get(crit, 0) + 1
        worst = np.min([np.asarray(r[b]['rms_position']) for b in BEATEN], axis=0)
        nn = np.asarray(r['nnftsmc']['rms_position'])
        tv = np.asarray(r[LEARNED]['torque_tv_per_s'])
        tv_nn = np.asarray(r['nnftsmc']['torque_tv_per_s'])
        j1 = int(np.argmax(d / worst))
        cells = [_cell(checks['below_laws'], j1, d[j1])]
        if 'tenth_nnftsmc' in checks:
            j = int(np.argmax(d / nn))
            cells.append(_cell(checks['tenth_nnftsmc'], j, d[j] / nn[j], True))
        else:
            cells.append('-')
        j = int(np.argmax(d / tde))
        cells.append(_cell(checks['near_tde'], j, d[j] / tde[j], True))
        j = int(np.argmax(tv / tv_nn))
        cells.append(_cell(checks['tv_tenth'], j, tv[j] / tv_nn[j], True))
        cells.append('PASS' if checks['finite'] else '**FAIL**')
        rows.append(f'| {name} | ' + ' '.join(f'{v:.2g}' for v in d) + ' | '
                    + ' '.join(f'{v:.2g}' for v in tde) + f' | {tv.max():.4g} | '
                    + ' | '.join(cells) + ' |')
    head = (f'| {robot} scenario | DDPG E_s1..E_s{n} rad | TDE-NNFTSMC E_s1..E_s{n} rad | '
            'DDPG max TV | below the four | 1/10 NNFTSMC | <= 1.05 TDE | TV <= 1/10 NNFTSMC '
            '| finite |')
    lines = [head, '|' + '---|' * 9] + rows
    passed, total = sum(counts.values()), sum(totals.values())
    lines.append('')
    lines.append(f'{robot}: **{passed} of {total} checks PASS** over {len(rows)} scenarios ('
                 + ', '.join(f'{k} {counts[k]}/{totals[k]}' for k in totals) + '); '
                 f'not a check: total TV <= 1/10 of NNFTSMC in {total_tv}/{len(rows)}.')
    return '\n'.join(lines)


def render(paths):
    """Return the Markdown of earlier ``--json`` reports of one robot, merged."""
    merged = None
    for path in paths:
        with open(path, encoding='utf-8') as f:
            report = json.load(f)
        if merged is None:
            merged = dict(report, scenarios={})
        elif report.get('robot') != merged['robot'] or report.get('steps') != merged['steps']:
            raise ValueError(f'{path}: robot {report.get("robot")} / steps {report.get("steps")}'
                             f', not {merged["robot"]} / {merged["steps"]}')
        merged['scenarios'].update(report['scenarios'])
    default = f'{merged["robot"]}_default'
    order = sorted(merged['scenarios'], key=lambda k: (k != default, k))
    merged['scenarios'] = {k: merged['scenarios'][k] for k in order}
    return markdown(merged)


def main(argv=None):
    """Run the laws on the arm's scenarios and print the goal checks (exit 1: a FAIL)."""
    p = argparse.ArgumentParser(prog='arm_goals', description=__doc__.split('\n\n')[0])
    p.add_argument('--robot', required=True, help='ur5 or panda (its shipped scenarios)')
    p.add_argument('--checkpoint', default=None,
                   help='DDPG checkpoint (default: checkpoints/ddpg_compensator_<robot>.npz; '
                   'none: a = 0)')
    p.add_argument('--steps', type=int, default=None,
                   help='ticks per run (default: each scenario whole, 10 s)')
    p.add_argument('--only', nargs='+', default=None, metavar='NAME',
                   help='only the scenarios whose name contains one of these')
    p.add_argument('--json', default=None, help='write every metric and check here')
    p.add_argument('--baseline', default=None,
                   help='take the five other laws from this earlier --json')
    p.add_argument('--others-only', action='store_true',
                   help='run only the five other laws, no checks (a --json for --baseline)')
    p.add_argument('--render', nargs='+', default=None, metavar='JSON',
                   help='run nothing: merge these --json reports and print the Markdown table')
    args = p.parse_args(argv)
    if args.render:
        print(render(args.render))
        return 0
    checkpoint = args.checkpoint or default_checkpoint_path(args.robot)
    if checkpoint == 'none':
        checkpoint = None
    if not checkpoint:
        print(f'arm_goals: no checkpoint for {args.robot}: DDPG-NNFTSMC runs with a = 0',
              file=sys.stderr)
    base = {}
    if args.baseline:
        with open(args.baseline, encoding='utf-8') as f:
            base = json.load(f)
        if base.get('robot') != args.robot or base.get('steps') != args.steps:
            raise ValueError(f'{args.baseline}: robot {base.get("robot")} / steps '
                             f'{base.get("steps")}, not {args.robot} / {args.steps}')
    paths = scenario_paths(args.robot)
    if args.only:
        paths = [x for x in paths if any(o in os.path.basename(x) for o in args.only)]
    report = {'robot': args.robot, 'steps': args.steps, 'checkpoint': checkpoint,
              'scenarios': {}}
    failed = total_tv_ok = 0
    for k, path in enumerate(paths):
        scenario = load_scenario(path)
        old = base.get('scenarios', {}).get(scenario.name, {}).get('results', {})
        results = {}
        for name in LAW_NAMES:
            if name != LEARNED and name in old:
                results[name] = old[name]
            elif name != LEARNED or not args.others_only:
                results[name] = run_law(scenario, name, checkpoint, args.steps)
        default = os.path.basename(path) == f'{args.robot}_default.yaml'
        checks = [] if args.others_only else check(results, default)
        print(f'\n{scenario.name} ({os.path.relpath(path)})')
        if not args.others_only:
            print(table(results, scenario.n))
        for crit, ok, detail in checks:
            print(f'  {"PASS" if ok else "FAIL"} {crit}: {detail}')
            failed += not ok
        if checks:
            ratio = total_tv_ratio(results)
            total_tv_ok += ratio <= TENTH
            print(f'  info tv_total (not a check): sum of TV = {ratio:.3f} x NNFTSMC')
        report['scenarios'][scenario.name] = {'path': os.path.relpath(path),
                                              'results': results,
                                              'checks': [list(c) for c in checks]}
        sys.stdout.flush()
        if args.json:  # after every scenario: a long run's results so far are kept
            with open(args.json, 'w', encoding='utf-8') as f:
                json.dump(report, f, indent=1)
    total = sum(len(s['checks']) for s in report['scenarios'].values())
    print(f'\n{args.robot}: {total - failed} of {total} checks PASS, {failed} FAIL '
          f'({len(paths)} scenarios, checkpoint {checkpoint or "none"})')
    if total:
        print(f'{args.robot}: total TV <= 1/10 of NNFTSMC in {total_tv_ok} of {len(paths)} '
              'scenarios (not a check)')
    return 1 if failed else 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
