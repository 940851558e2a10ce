"""
``train``: headless, vectorised training of the DDPG compensator; writes a checkpoint.

Example (the command that produced the shipped checkpoint, see ``doc/ddpg.md``)::

    train --seed 0 --output checkpoints/ddpg_compensator.npz

Without ``--output`` it writes ``runs/ddpg_compensator.npz``: no run overwrites the shipped
checkpoint unless asked to.

The .npz holds the actors as the flat weight vector of :mod:`nnftsmc_ros.learning.compensator`
plus JSON metadata (command, configuration, training log, wall time, updates per second and
the default-scenario metrics); ``--torch-output`` also saves the full agents (actors, critics,
targets, optimisers) for resuming.
"""

import argparse
import dataclasses
import json
import os
import sys
import time

from nnftsmc_ros.learning.compensator import save_checkpoint


def config_to_dict(config):
    """Return a JSON-friendly dict of a :class:`TrainConfig`."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            value = dataclasses.asdict(value)
        elif hasattr(value, '_asdict'):
            value = value._asdict()
        out[f.name] = value
    return out


def build_parser():
    """Return the argument parser."""
    from nnftsmc_ros.learning.training import TrainConfig
    d = TrainConfig()
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='train', description=__doc__.split('\n\n')[0].strip())
    p.formatter_class = HelpFormatter
    p.add_argument('--seed', type=int, default=d.seed)
    p.add_argument('--n-envs', type=int, default=d.n_envs, help='simulated arms in parallel')
    p.add_argument('--warm-steps', type=int, default=d.warm_steps,
                   help='env ticks of the supervised warm start')
    p.add_argument('--ddpg-steps', type=int, default=d.ddpg_steps,
                   help='env ticks of DDPG training')
    p.add_argument('--threads', type=int, default=d.threads, help='torch threads')
    p.add_argument('--noise', type=float, default=d.noise_sigma,
                   help='exploration noise std (normalised action, eq. 27)')
    p.add_argument('--bc-weight', type=float, default=d.ddpg.bc_weight,
                   help='weight of the behaviour-cloning term in the DDPG actor loss (0: pure)')
    p.add_argument('--actor-lr', type=float, default=d.ddpg.actor_lr)
    p.add_argument('--critic-lr', type=float, default=d.ddpg.critic_lr)
    p.add_argument('--gamma', type=float, default=d.ddpg.gamma, help='discount (eq. 23)')
    p.add_argument('--critic-warmup', type=int, default=d.critic_warmup,
                   help='DDPG updates with the actor frozen')
    p.add_argument('--reward-tracking', type=float, default=d.reward.e1,
                   help='weight of the (e1/0.1)^2 and (e2/1)^2 reward terms')
    p.add_argument('--reward-du', type=float, default=d.reward.du,
                   help='weight of the action-rate reward term')
    p.add_argument('--output', default=os.path.join('runs', 'ddpg_compensator.npz'),
                   help='checkpoint to write; the shipped checkpoints/ddpg_compensator.npz is '
                   'overwritten only when named here (default: runs/ddpg_compensator.npz)')
    p.add_argument('--scenario', default=None, metavar='FILE',
                   help='scenario of the evaluation at the end (default: paper_default; '
                   'training runs on its own randomised arms)')
    p.add_argument('--torch-output', default=None, help='also save the full agents (.pt)')
    p.add_argument('--no-eval', action='store_true',
                   help='skip the default-scenario evaluation at the end')
    p.add_argument('--quiet', action='store_true')
    return p


def main(argv=None):
    """Train, evaluate on the default scenario, write the checkpoint; return 0 on success."""
    args = build_parser().parse_args(argv)
    # Bad paths fail now, not after the training.
    from nnftsmc_ros.arm.scenario import load_scenario
    scenario = load_scenario(args.scenario) if args.scenario else None
    for path in (args.output, args.torch_output):
        if path and os.path.isdir(path):
            raise ValueError(f'output {path!r} is a directory, not a file')
    import torch

    from nnftsmc_ros.learning.training import evaluate, LAW_GAINS, TrainConfig, train
    config = dataclasses.replace(
        TrainConfig(), seed=args.seed, n_envs=args.n_envs, warm_steps=args.warm_steps,
        ddpg_steps=args.ddpg_steps, threads=args.threads, noise_sigma=args.noise,
        critic_warmup=args.critic_warmup,
        reward=dataclasses.replace(TrainConfig().reward, e1=args.reward_tracking,
                                   e2=args.reward_tracking, du=args.reward_du),
        ddpg=TrainConfig().ddpg._replace(bc_weight=args.bc_weight, actor_lr=args.actor_lr,
                                         critic_lr=args.critic_lr, gamma=args.gamma))

    def progress(entry):
        if not args.quiet:
            print(json.dumps(entry), flush=True)

    result = train(config, progress=progress)
    meta = {
        'command': 'train ' + ' '.join(sys.argv[1:] if argv is None else argv),
        'config': config_to_dict(config),
        'law': 'ddpg_nnftsmc', 'law_gains': dict(LAW_GAINS),
        'wall_s': result.wall_s, 'env_ticks': result.env_ticks,
        'transitions': result.transitions, 'updates': result.updates,
        'updates_per_s': result.updates / result.wall_s,
        'agent_updates_per_s': 2 * result.updates / result.wall_s,
        'timings': result.timings, 'log': result.log,
        'created': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        'torch': torch.__version__,
    }
    if not args.no_eval:
        m = evaluate(result.weights, scenario)
        keys = ('rms_position', 'rms_velocity', 'torque_tv_per_s')
        if scenario is None:
            meta['default_scenario'] = {k: m[k] for k in keys}
        else:
            meta['scenario'] = dict({k: m[k] for k in keys}, name=scenario.name,
                                    path=os.path.abspath(args.scenario))
    save_checkpoint(args.output, result.weights, meta)
    if args.torch_output:
        torch.save({'agents': [a.state_dict() for a in result.agents],
                    'config': config_to_dict(config)}, args.torch_output)
    summary = {'output': args.output, 'wall_s': round(result.wall_s, 2),
               'updates': result.updates,
               'updates_per_s': round(result.updates / result.wall_s, 1),
               'weights_version': result.weights.version}
    for key in ('default_scenario', 'scenario'):
        if key in meta:
            summary[key] = meta[key]
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
