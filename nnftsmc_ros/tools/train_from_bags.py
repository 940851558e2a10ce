"""
``train_from_bags``: train the DDPG compensator offline from bags of recorded runs.

Example (see ``doc/train_from_bags.md``)::

    python -m nnftsmc_ros.tools.train_from_bags runs/bags/* --output ckpt.npz

Each bag gives transitions: its /ddpg/transitions rows if it has them, else rows rebuilt from
/joint_states, /reference and /effort_controller/commands (:mod:`nnftsmc_ros.bags.dataset`;
any law's run).  ``--scenario`` is the scenario the runs used (the arm: its ``robot:`` key,
the paper arm when absent; nominal model, dt, reference acceleration): once for all bags or
once per bag, in order, all of one arm.  One actor per joint of that arm; the bags' states
must name its joints.  Training is the warm start on u*
then DDPG from the fixed replay (:mod:`nnftsmc_ros.learning.bag_training`).  The checkpoint's
JSON metadata holds the command, the bags with their reports and the training log.
``--eval-scenario`` (repeatable) prints the trained and the untrained compensator's metrics.

The actor saved is the better one on the held-out rows (MSE to u*): the one after the DDPG
phase, or, if that phase made the held-out error worse, the one after the warm start (said
on stderr and recorded as ``kept`` in the metadata).
"""

import argparse
import dataclasses
import json
import math
import sys
import time


def build_parser():
    """Return the argument parser."""
    from nnftsmc_ros.learning.bag_training import OfflineConfig
    d = OfflineConfig()
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='train_from_bags',
                                description=__doc__.split('\n\n')[0].strip(' `\n'))
    p.formatter_class = HelpFormatter
    p.add_argument('bags', nargs='+', help='bag directories or .mcap files')
    p.add_argument('--output', required=True, help='checkpoint to write (.npz)')
    p.add_argument('--scenario', action='append', default=None,
                   help='scenario YAML of the runs: once for all bags or once per bag '
                   '(default: paper_default)')
    p.add_argument('--ddqd', choices=('auto', 'scenario', 'diff'), default='auto',
                   help='reference acceleration: from the scenario, by differencing '
                   '/reference velocity, or auto (scenario if its reference matches the bag)')
    p.add_argument('--seed', type=int, default=d.seed)
    p.add_argument('--warm-updates', type=int, default=d.warm_updates,
                   help='supervised warm-start steps (regress the actor on u*)')
    p.add_argument('--ddpg-updates', type=int, default=d.ddpg_updates,
                   help='DDPG steps from the fixed replay')
    p.add_argument('--critic-warmup', type=int, default=d.critic_warmup)
    p.add_argument('--batch-size', type=int, default=d.batch_size)
    p.add_argument('--bc-weight', type=float, default=d.ddpg.bc_weight)
    p.add_argument('--actor-lr', type=float, default=d.ddpg.actor_lr)
    p.add_argument('--holdout', type=float, default=d.holdout,
                   help='share of the rows kept out for the logged u* MSE')
    p.add_argument('--threads', type=int, default=d.threads, help='torch threads')
    p.add_argument('--eval-scenario', action='append', default=[],
                   help='after training, run trained and untrained on this scenario')
    p.add_argument('--eval-steps', type=int, default=None, help='ticks of each evaluation')
    p.add_argument('--quiet', action='store_true')
    return p


def _scenarios(args):
    from nnftsmc_ros.arm.scenario import load_scenario
    paths = args.scenario or [None]
    if len(paths) not in (1, len(args.bags)):
        raise SystemExit(f'train_from_bags: give --scenario once or once per bag '
                         f'({len(args.bags)}), not {len(paths)} times')
    scenarios = [load_scenario(p) for p in paths]
    return scenarios * len(args.bags) if len(scenarios) == 1 else scenarios


def untrained_bags(paths):
    """
    Return {bag: its compensator note} of the bags marked as runs of untrained actors.

    ``headless_bag --checkpoint untrained`` writes ``custom_data``
    ``nnftsmc_ros.compensator: untrained ...`` into the bag's metadata.yaml.
    """
    from nnftsmc_ros.bags import BagReader
    from nnftsmc_ros.log_text import UNTRAINED_MARK
    found = {}
    for path in paths:
        custom = (BagReader(path).metadata or {}).get('custom_data') or {}
        note = str(custom.get('nnftsmc_ros.compensator', ''))
        if note.startswith(UNTRAINED_MARK):
            found[path] = note
    return found


def _arm(scenarios):
    """Return (robot name or None, n joints) of the scenarios; one arm for all, else exit."""
    arms = {(s.robot.name if s.robot is not None else None, s.n) for s in scenarios}
    if len(arms) != 1:
        raise SystemExit('train_from_bags: the scenarios name different arms ('
                         + ', '.join(sorted(f'{r or "paper_arm"} ({n} joints)' for r, n in arms))
                         + '); train one arm at a time')
    return arms.pop()


def _metrics(weights, scenario, steps):
    from nnftsmc_ros.learning.training import evaluate
    m = evaluate(weights, scenario, steps=steps)
    return {k: m[k] for k in ('rms_position', 'rms_velocity', 'torque_tv_per_s')}


def choose_actor(result):
    """
    Return (weights, kept, note): the better of the warm-started and the final actor.

    ``kept`` is ``'final'`` or ``'warm_start'``; the final actor is kept unless its
    held-out MSE to u* is worse (higher) than right after the warm start.  Without a warm
    phase, a DDPG phase or held-out rows (NaN errors) there is nothing to compare: final.
    """
    warm = result.extra.get('warm_weights')
    warm_mse = result.extra.get('warm_holdout_mse')
    final_mse = result.log[-1].get('holdout_mse') if result.log else None
    comparable = (warm is not None and result.updates > warm.version and warm_mse is not None
                  and final_mse is not None and math.isfinite(warm_mse)
                  and math.isfinite(final_mse))
    if comparable and final_mse > warm_mse:
        return warm, 'warm_start', (
            f'the DDPG phase made the held-out error worse ({final_mse:.3g} vs {warm_mse:.3g} '
            f'after the warm start, {final_mse / warm_mse:.2f}x): keeping the warm-started '
            f'actor (version {warm.version})')
    return result.weights, 'final', None


def main(argv=None):
    """Read the bags, train, write the checkpoint; return 0 (1 on a bag error)."""
    args = build_parser().parse_args(argv)
    from nnftsmc_ros.bags import BagError
    from nnftsmc_ros.bags.dataset import load_bags
    from nnftsmc_ros.learning.arm_design import design_for
    from nnftsmc_ros.learning.bag_training import OfflineConfig, train_offline
    from nnftsmc_ros.learning.compensator import ActorWeights, save_checkpoint
    from nnftsmc_ros.arm.scenario import load_scenario, ScenarioError
    try:
        scenarios = _scenarios(args)
        robot, n_joints = _arm(scenarios)
        design = design_for(robot, n_joints)
        t0 = time.perf_counter()
        rows, reports = load_bags(args.bags, scenarios, design, ddqd=args.ddqd)
        read_s = time.perf_counter() - t0
    except (BagError, ScenarioError, OSError) as exc:
        print(f'train_from_bags: {exc}', file=sys.stderr)
        return 1
    for rep in reports:
        if not args.quiet:
            print(rep.summary(), flush=True)
    untrained = untrained_bags(args.bags)
    for path, note in untrained.items():
        print(f'train_from_bags: warning: {path} is a run of ddpg_nnftsmc with {note}, not '
              'of a trained law: its torques track poorly, and the actor learned from it may '
              'too (record the shipped checkpoint or another law instead)', file=sys.stderr,
              flush=True)
    if rows.shape[0] < 2 * args.batch_size:
        print(f'train_from_bags: only {rows.shape[0]} transitions in the bags; need at least '
              f'{2 * args.batch_size}', file=sys.stderr)
        return 1
    base = OfflineConfig()
    config = dataclasses.replace(
        base, seed=args.seed, warm_updates=args.warm_updates, ddpg_updates=args.ddpg_updates,
        critic_warmup=args.critic_warmup, batch_size=args.batch_size, holdout=args.holdout,
        threads=args.threads, design=design,
        ddpg=base.ddpg._replace(bc_weight=args.bc_weight, actor_lr=args.actor_lr))

    def progress(entry):
        if not args.quiet:
            print(json.dumps(entry), flush=True)

    result = train_offline(rows, config, progress)
    weights, kept, note = choose_actor(result)
    if note:
        print(f'train_from_bags: {note}', file=sys.stderr, flush=True)
    meta = {
        'command': 'train_from_bags ' + ' '.join(sys.argv[1:] if argv is None else argv),
        'source': 'bags', 'robot': robot or 'paper_arm', 'n_joints': n_joints,
        'bags': [r.to_dict() for r in reports],
        'config': {k: (v._asdict() if hasattr(v, '_asdict') else
                       dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v)
                   for k, v in dataclasses.asdict(config).items()},
        'transitions': int(rows.shape[0]), 'read_s': read_s, 'wall_s': result.wall_s,
        'updates': result.updates, 'log': result.log, 'kept': kept,
        'untrained_bags': untrained,
        'warm_holdout_mse': result.extra.get('warm_holdout_mse'),
        'created': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
    }
    evals = {}
    for path in args.eval_scenario:
        scenario = load_scenario(path)
        evals[scenario.name] = {
            'trained': _metrics(weights, scenario, args.eval_steps),
            'untrained': _metrics(ActorWeights.random(design, seed=args.seed), scenario,
                                  args.eval_steps)}
    if evals:
        meta['evaluation'] = evals
    save_checkpoint(args.output, weights, meta)
    summary = {'output': args.output, 'bags': len(reports), 'transitions': int(rows.shape[0]),
               'read_s': round(read_s, 2), 'train_s': round(result.wall_s, 2),
               'updates': result.updates, 'holdout_mse': result.log[-1].get('holdout_mse'),
               'warm_holdout_mse': result.extra.get('warm_holdout_mse'), 'kept': kept,
               'evaluation': evals}
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
