"""
``train``: headless, vectorised training of the DDPG compensator; writes a checkpoint.

Example (the command that produced the shipped checkpoint, see ``doc/ddpg.md``)::

    train --seed 0 --output checkpoints/ddpg_compensator.npz

A URDF arm (issue 22, ``doc/n_joints_training.md``): ``--robot ur5|panda|URDF`` (or the robot of
``--scenario``) trains one agent per joint on that arm with its recipe
(``training.ROBOT_RECIPES``): the expert prior plus c_j times a residual MLP per joint,
selected by the per-arm validation cost with the expert itself (tick 0) a candidate that wins
ties (``training.ROBOT_RECIPE_PRIOR``; the recipe of the shipped
``checkpoints/ddpg_compensator_panda.npz``); ``--no-prior`` plain actors imitating the
time-delay expert (last session's recipe, ``ROBOT_RECIPE_COMMON``; the default with the RL
stage, which does not carry the prior; doc/n_joints_training.md)::

    train --robot panda --seed 0 --output checkpoints/ddpg_compensator_panda.npz
    train --robot panda --seed 0 --no-prior --output runs/ddpg_compensator_panda.npz

Without ``--output`` it writes ``runs/ddpg_compensator.npz`` (a URDF arm:
``runs/ddpg_compensator_<robot>.npz``): no run overwrites a shipped checkpoint unless asked to.
A URDF arm's checkpoint holds no wall-clock value (the command names the output by its file
name), so the same command gives the same file bit for bit (``cmp``); the run's wall times go
to ``<output>.timing.json`` beside it.

The .npz holds the actors as the flat weight vector of :mod:`nnftsmc_ros.learning.compensator`
plus JSON metadata (command, configuration, training log, wall time, updates per second and
the default-scenario metrics); ``--torch-output`` also saves the full agents (actors, critics,
targets, optimisers) for resuming.

Numerics are pinned (:mod:`nnftsmc_ros.learning.numerics`: torch's AVX2 kernels, MKL's
COMPATIBLE branch, numpy's baseline loops, set before numpy and torch are loaded), so the same
command gives the same weights bit for bit on any x86-64 CPU with AVX2;
``--host-numerics`` lets the libraries pick their kernels by the CPU instead (how the shipped
checkpoint was made).  The checkpoint's metadata says which numerics were in force.
"""

import argparse
import dataclasses
import json
import math
import os
import sys
import time

# No numpy or torch at module level: main pins their numerics before they are loaded.
from nnftsmc_ros.learning import numerics

#: The option that leaves the numerics to the host (read before the parser, which loads torch).
HOST_NUMERICS = '--host-numerics'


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


def rl_config_to_dict(config):
    """
    Return the checkpoint metadata of an :class:`~nnftsmc_ros.learning.rl.RLConfig`.

    As :func:`config_to_dict`, the arms' ``base`` left out (None: the first stage's
    ``config`` holds it), and ``a_max_per_limit`` only when set (off, the metadata is the
    same as before the option).
    """
    out = config_to_dict(config) | {'base': None}
    if config.a_max_per_limit is None:
        del out['a_max_per_limit']
    return out


def _rl_arguments(p):
    """Add the options of the closed-loop RL stage (:mod:`nnftsmc_ros.learning.rl`)."""
    from nnftsmc_ros.learning.rl import RLConfig
    r = RLConfig()
    g = p.add_argument_group('closed-loop RL stage (learning/rl.py; off with --rl-steps 0)')
    g.add_argument('--rl-steps', type=int, default=0,
                   help='env ticks of the RL stage after the warm start / DDPG (0: none)')
    g.add_argument('--rl-start', default=None,
                   help='start the RL stage from this checkpoint (skips warm start and DDPG)')
    g.add_argument('--rl-decision-period', type=int, default=r.decision_period,
                   help='ticks per decision (action repeat)')
    g.add_argument('--rl-n-step', type=int, default=r.n_step, help='n-step return (decisions)')
    g.add_argument('--rl-gamma', type=float, default=r.gamma, help='discount per decision')
    g.add_argument('--rl-actor-lr', type=float, default=r.agent.actor_lr)
    g.add_argument('--rl-critic-lr', type=float, default=r.agent.critic_lr)
    g.add_argument('--rl-noise', type=float, default=r.noise_sigma,
                   help='exploration noise std (normalised action)')
    g.add_argument('--rl-critic-warmup', type=int, default=r.critic_warmup)
    g.add_argument('--rl-bc-start', type=float, default=r.bc_start,
                   help='weight of (mu - mu_start)^2 at the first actor update')
    g.add_argument('--rl-bc-end', type=float, nargs='+', default=[r.bc_end], metavar='W',
                   help='floor of the BC weight after the decay: one for every joint, or '
                   'one per joint (e.g. 0.2 1.0 on the paper arm holds joint 2 nearer its '
                   'start)')
    g.add_argument('--rl-bc-decay', type=float, default=r.bc_decay,
                   help='share of the actor updates over which the BC weight decays')
    g.add_argument('--rl-single-critic', action='store_true', help='no TD3 twin critics')
    g.add_argument('--rl-central-critic', action='store_true',
                   help="centralised critic (MADDPG): joint j's critic(s) see both joints' "
                   'features [Gamma_j, Gamma_k] and a_j, the actor still Gamma_j only '
                   '(training only; DDPGConfig.central_critic)')
    g.add_argument('--rl-critic-hidden', type=_hidden_size, nargs='+',
                   default=list(r.agent.critic_hidden), metavar='H',
                   help="two hidden layer sizes of the RL stage's critic(s) (training only, "
                   "the actors and the weight format are unchanged; default: the paper's "
                   '32 32; DDPGConfig.critic_hidden)')
    g.add_argument('--rl-grad-clip', type=float, default=r.agent.grad_clip,
                   help='max gradient norm of actor and critic steps (0: none)')
    g.add_argument('--rl-policy-delay', type=int, default=r.agent.policy_delay)
    g.add_argument('--rl-target-noise', type=float, default=r.agent.target_noise)
    g.add_argument('--rl-reward-scale', type=float, default=r.reward.scale)
    g.add_argument('--rl-logit-bound', type=float, default=0.0,
                   help='pure RL: penalise actor logits beyond +-this (weight 1; 0: off)')
    g.add_argument('--rl-final-init', type=float, default=r.agent.final_init, metavar='BOUND',
                   help='draw the last layers of the RL actors and critics from U[-BOUND, '
                   'BOUND] (Lillicrap et al. 2016: 3e-3; an untrained actor then starts as '
                   'the base law, a ~ 0; with a start actor only the critics change); 0: '
                   'PyTorch default init')
    g.add_argument('--rl-reward-e2', type=float, default=r.reward.e2,
                   help='weight of the velocity-error term')
    g.add_argument('--rl-reward-du', type=float, default=r.reward.du,
                   help='weight of the action-rate term')
    g.add_argument('--rl-clamp-bound', action='store_true',
                   help="penalise |u| beyond u_bound times the share of a_max the plant's "
                   'torque clamp applies, per joint (RLReward.clamp_bound; default: beyond '
                   '0.9 on every joint)')
    g.add_argument('--rl-a-max-per-limit', type=float, default=None, metavar='K',
                   help='URDF arm: bound the compensation of each joint by K times its '
                   'effort limit, a_max_j = min(a_max_j, K limit_j) (RLConfig.'
                   "a_max_per_limit; Panda's wrists 50 -> 12 N m at K = 1); default: the "
                   "recipe's a_max")
    g.add_argument('--rl-reward-cross', type=_cross_weight, nargs='+', default=[0.0],
                   metavar='X',
                   help="joint-coupling weight: joint j's reward also pays X times the mean "
                   "of the other joints' error terms (RLReward.cross); one weight (every "
                   'joint) or one per joint (e.g. 0.5 0 on the paper arm: joint 1 pays for '
                   'joint 2); 0: off')
    g.add_argument('--rl-initial-error', type=float, nargs=2, default=list(r.initial_error),
                   metavar=('START', 'END'), help='curriculum of the initial error, rad')
    g.add_argument('--rl-curriculum', type=float, default=r.curriculum,
                   help='share of the stage over which the curriculum moves')
    g.add_argument('--rl-validate-every', type=int, default=r.validate_every)
    g.add_argument('--rl-validation-arms', type=int, default=r.validation_arms)
    g.add_argument('--rl-validation-s', type=float, default=r.validation_s)
    g.add_argument('--rl-no-joint-select', action='store_true',
                   help="do not combine each joint's best validated actor")
    g.add_argument('--rl-validation-seed', type=int, default=None,
                   help='seed of the validation arms (default: seed + 5000)')


def _cross_weight(text):
    """Return one --rl-reward-cross weight (argparse type: finite, >= 0, else exit 2)."""
    try:
        value = float(text)
    except ValueError:
        value = float('nan')
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f'must be a finite weight >= 0, got {text!r}')
    return value


def _hidden_size(text):
    """Return one --rl-critic-hidden layer size (argparse type: int 1..4096, else exit 2)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 4096:
        raise argparse.ArgumentTypeError(f'must be a layer size (integer 1..4096), got '
                                         f'{text!r}')
    return value


def _per_joint(values):
    """Return a per-joint option's values as one float (both joints) or a (j1, j2) tuple."""
    return float(values[0]) if len(values) == 1 else tuple(float(v) for v in values)


def rl_config_from_args(args, base):
    """Return the :class:`RLConfig` of the command line (``base``: the TrainConfig)."""
    from nnftsmc_ros.learning.rl import RLConfig
    r = RLConfig()
    return dataclasses.replace(
        r, steps=args.rl_steps, decision_period=args.rl_decision_period,
        n_step=args.rl_n_step, gamma=args.rl_gamma, noise_sigma=args.rl_noise,
        critic_warmup=args.rl_critic_warmup, bc_start=args.rl_bc_start,
        bc_end=_per_joint(args.rl_bc_end), bc_decay=args.rl_bc_decay, seed=args.seed,
        threads=args.threads,
        initial_error=tuple(args.rl_initial_error), curriculum=args.rl_curriculum,
        validate_every=args.rl_validate_every, validation_arms=args.rl_validation_arms,
        validation_s=args.rl_validation_s, validation_seed=args.rl_validation_seed,
        per_joint_select=not args.rl_no_joint_select, base=base,
        agent=r.agent._replace(actor_lr=args.rl_actor_lr, critic_lr=args.rl_critic_lr,
                               twin_critics=not args.rl_single_critic,
                               policy_delay=args.rl_policy_delay, grad_clip=args.rl_grad_clip,
                               target_noise=args.rl_target_noise,
                               logit_bound=args.rl_logit_bound,
                               rl_logit_weight=1.0 if args.rl_logit_bound > 0 else 0.0,
                               final_init=args.rl_final_init,
                               central_critic=args.rl_central_critic,
                               critic_hidden=tuple(args.rl_critic_hidden)),
        reward=dataclasses.replace(r.reward, scale=args.rl_reward_scale, e2=args.rl_reward_e2,
                                   du=args.rl_reward_du, cross=_per_joint(args.rl_reward_cross),
                                   clamp_bound=args.rl_clamp_bound),
        a_max_per_limit=args.rl_a_max_per_limit)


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
    p.add_argument('--threads', type=int, default=d.threads,
                   help='torch threads')
    p.add_argument('--validate-every', type=int, default=d.validate_every, metavar='TICKS',
                   help='env ticks between validations of the DDPG phase, each keeping the '
                   'best actor (0: none, the last actor is kept)')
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
    p.add_argument('--lambda-large', type=float, default=d.design.lambda_large,
                   metavar='PER_S',
                   help='slope of the designed reaching reference far from the surface, 1/s '
                   '(CompensatorDesign.lambda_large: e2_ref = -(lambda_l e1 + (lambda_s - '
                   'lambda_l) e_c tanh(e1/e_c)), the expert the actor is warm-started on)')
    p.add_argument('--torque-limit', type=float, nargs='+', default=None, metavar='N_M',
                   help='torque limit of the training plant, N m: one number (both joints) '
                   'or two (e.g. 400 200, the plant default of the scenarios); default: '
                   'unlimited '
                   '(the shipped run)')
    p.add_argument('--feature-clip', type=float, nargs='+', default=None, metavar='BOUND',
                   help='clip the actor inputs Gamma (after the division by the feature '
                   'scales: e1/0.01 rad, e2/0.5 rad/s, s/0.01, d_hat/50 N m, a_prev) to '
                   '[-BOUND, BOUND]: one bound (all features) or 5 (one per feature, inf: '
                   'that one unclipped); in the warm start, the RL stage and, stored in the '
                   'checkpoint, on the tick; default: no clip (the shipped run)')
    p.add_argument('--feature-squash', choices=('clip', 'tanh'), default='clip',
                   help='how --feature-clip bounds a feature x = raw / scale: clip (the hard '
                   'clip, the default) or tanh (the saturating rescale BOUND tanh(x / BOUND), '
                   'slope 1 at 0); stored in the checkpoint and the weight message (format 3) '
                   'like the clip; needs --feature-clip')
    _rl_arguments(p)
    p.add_argument('--output', default=os.path.join('runs', 'ddpg_compensator.npz'),
                   help='checkpoint to write; the shipped checkpoints/ddpg_compensator.npz is '
                   'overwritten only when named here (default: runs/ddpg_compensator.npz)')
    p.add_argument('--scenario', default=None, metavar='FILE',
                   help='scenario of the evaluation at the end (default: paper_default, a '
                   "URDF arm's <robot>_default; training runs on its own randomised arms); "
                   'its robot is the one trained unless --robot names it')
    p.add_argument('--robot', default=None, metavar='NAME_OR_URDF',
                   help='train for this URDF arm (ur5, panda or a URDF path), one agent per '
                   "joint (default: the scenario's robot, else the paper's two-link arm)")
    p.add_argument('--prior', action=argparse.BooleanOptionalAction, default=None,
                   help='a URDF arm: the expert prior plus a residual MLP per joint, selected '
                   'by the per-arm validation cost (the default, the shipped recipe; with the '
                   'RL stage the default is --no-prior); --no-prior: plain actors imitating '
                   'the expert (doc/n_joints_training.md)')
    p.add_argument('--residual-scale', choices=('none', 'expert_median'), default=None,
                   help="with --prior: the residual's output scale c_j per joint (default: "
                   "the recipe's, training.ROBOT_RECIPE_PRIOR)")
    p.add_argument('--validation', choices=('absolute', 'per_joint', 'per_arm'), default=None,
                   help="a URDF arm: the validation cost (default: the recipe's)")
    p.add_argument('--validation-tv-weight', type=float, default=None,
                   help='share of the torque-TV ratio in the per_arm cost (default: the '
                   "recipe's)")
    p.add_argument('--selection-margin', type=float, default=None,
                   help='a validated actor replaces the best so far only if its cost is lower '
                   "by more than this (default: the recipe's)")
    p.add_argument('--joint-selection', action=argparse.BooleanOptionalAction, default=None,
                   help="with the per_arm cost: also validate the mix of each joint's best "
                   "validated actor (default: the recipe's)")
    p.add_argument('--torch-output', default=None, help='also save the full agents (.pt)')
    p.add_argument('--no-eval', action='store_true',
                   help='skip the default-scenario evaluation at the end')
    p.add_argument(HOST_NUMERICS, action='store_true',
                   help='let torch, MKL and numpy pick their kernels by this CPU (the weights '
                   'then differ between CPUs; the shipped checkpoint was made so) instead of '
                   'the pinned numerics (learning/numerics.py: the same weights on any x86-64 '
                   'CPU with AVX2)')
    p.add_argument('--quiet', action='store_true')
    return p


#: Options that override a URDF arm's recipe (training.ROBOT_RECIPE_*), as TrainConfig fields.
RECIPE_OPTIONS = ('residual_scale', 'validation', 'validation_tv_weight', 'selection_margin',
                  'joint_selection')

#: Metadata keys that depend on the clock (a URDF arm's checkpoint keeps them apart).
CLOCK_KEYS = ('wall_s', 'updates_per_s', 'agent_updates_per_s', 'timings', 'created')


class RobotChoice:
    """The URDF arm of a run: ``source`` (name or URDF path), ``name``, ``joint_names``."""

    def __init__(self, source, model):
        self.source, self.name, self.joint_names = source, model.name, model.joint_names


def resolve_robot(robot, scenario):
    """
    Return the :class:`RobotChoice` of ``--robot`` / the scenario's robot, or None (paper arm).

    A ``--robot`` other than the scenario's robot is refused (ValueError, one line).
    """
    from nnftsmc_ros.arm.urdf_model import UrdfModel
    own = getattr(scenario, 'robot', None)  # None: the paper arm (or no scenario)
    if robot is None:
        return None if own is None else RobotChoice(own.source, UrdfModel.load(own.source))
    if robot == 'paper_arm':
        if own is not None:
            raise ValueError(f'--robot paper_arm, but the scenario is for {own.name}')
        return None
    model = UrdfModel.load(robot)
    if scenario is not None and (own is None or own.name != model.name):
        raise ValueError(f'--robot {robot}, but the scenario is for '
                         f'{own.name if own is not None else "the paper arm"}')
    return RobotChoice(robot, model)


def robot_default_scenario(robot):
    """Return the path of the shipped ``<robot>_default.yaml`` (None: none ships for it)."""
    from nnftsmc_ros.package_files import find_shipped_file
    return find_shipped_file('config', 'scenarios', f'{robot.name}_default.yaml')


def _named_output(words):
    """Return the command words with the --output path cut to its file name."""
    out = list(words)
    for i, word in enumerate(out):
        if word == '--output' and i + 1 < len(out):
            out[i + 1] = os.path.basename(out[i + 1])
        elif word.startswith('--output='):
            out[i] = '--output=' + os.path.basename(word.split('=', 1)[1])
    return out


def _no_first_stage(rl, config):
    """Return a TrainResult-like record for a run that only has the RL stage."""
    from nnftsmc_ros.learning.training import TrainResult
    return TrainResult(rl.agents, rl.weights, [], 0.0, 0, 0, 0, config)


def main(argv=None):
    """Train, evaluate on the default scenario, write the checkpoint; return 0 on success."""
    words = sys.argv[1:] if argv is None else list(argv)
    if HOST_NUMERICS not in words:
        numerics.pin_environment()  # before build_parser loads numpy and torch
    parser = build_parser()
    args = parser.parse_args(argv)
    if len(args.rl_critic_hidden) != 2:
        parser.error(f'argument --rl-critic-hidden: 2 layer sizes (H1 H2), got '
                     f'{len(args.rl_critic_hidden)}')
    if args.validate_every < 0:
        parser.error(f'argument --validate-every: must be >= 0 ticks, got {args.validate_every}')
    # Bad paths fail now, not after the training.
    from nnftsmc_ros.arm.scenario import load_scenario
    scenario = load_scenario(args.scenario) if args.scenario else None
    robot = resolve_robot(args.robot, scenario)
    if robot is not None and scenario is None:
        args.scenario = robot_default_scenario(robot)
        scenario = load_scenario(args.scenario) if args.scenario else None
    from nnftsmc_ros.learning.rl import (check_a_max_per_limit, check_bc_end, check_central,
                                         check_cross)
    joints = 2 if robot is None else len(robot.joint_names)
    for name, values, check in (('--rl-reward-cross', args.rl_reward_cross, check_cross),
                                ('--rl-bc-end', args.rl_bc_end, check_bc_end),
                                ('--rl-central-critic', args.rl_central_critic, check_central)):
        try:  # refused now, not after the warm start
            check(values if name == '--rl-central-critic' else _per_joint(values), joints)
        except ValueError as exc:
            parser.error(f'argument {name}: {exc}')
    try:
        check_a_max_per_limit(args.rl_a_max_per_limit, robot is not None)
    except ValueError as exc:
        parser.error(f'argument --rl-a-max-per-limit: {exc}')
    if robot is not None and args.output == parser.get_default('output'):
        args.output = os.path.join('runs', f'ddpg_compensator_{robot.name}.npz')
    for path in (args.output, args.torch_output):
        if path and os.path.isdir(path):
            raise ValueError(f'output {path!r} is a directory, not a file')
    from nnftsmc_ros.arm.limits import parse_torque_limit
    limit = args.torque_limit
    limit = parse_torque_limit(limit[0] if limit and len(limit) == 1 else limit,
                               '--torque-limit')
    if not (math.isfinite(args.lambda_large) and args.lambda_large >= 0.0):
        raise ValueError(f'--lambda-large must be a finite slope >= 0 1/s, got '
                         f'{args.lambda_large!r}')
    if not (math.isfinite(args.rl_final_init) and args.rl_final_init >= 0.0):
        raise ValueError(f'--rl-final-init must be a finite bound >= 0, got '
                         f'{args.rl_final_init!r}')
    from nnftsmc_ros.learning.compensator import check_feature_clip, check_feature_squash
    feature_clip = None
    if args.feature_clip is not None:
        feature_clip = tuple(check_feature_clip(args.feature_clip, name='--feature-clip'))
    feature_squash = check_feature_squash(args.feature_squash, feature_clip, '--feature-squash')
    import torch

    from nnftsmc_ros.learning.compensator import save_checkpoint
    from nnftsmc_ros.learning.training import (evaluate, LAW_GAINS, robot_config, TrainConfig,
                                               train)
    state = numerics.in_force()
    state['pinned'] = numerics.is_pinned(state)
    if not args.host_numerics and not state['pinned']:
        print(f'train: warning: numerics not pinned ({numerics.describe(state)}; numpy or '
              'torch was loaded before train started, or this CPU has no AVX2): the weights '
              'may differ on another CPU', file=sys.stderr, flush=True)
    config = dataclasses.replace(
        TrainConfig(), seed=args.seed, torque_limit=limit, n_envs=args.n_envs,
        warm_steps=args.warm_steps,
        ddpg_steps=args.ddpg_steps, threads=args.threads, noise_sigma=args.noise,
        validate_every=args.validate_every,
        critic_warmup=args.critic_warmup,
        design=dataclasses.replace(TrainConfig().design, lambda_large=args.lambda_large,
                                   feature_clip=feature_clip, feature_squash=feature_squash),
        reward=dataclasses.replace(TrainConfig().reward, e1=args.reward_tracking,
                                   e2=args.reward_tracking, du=args.reward_du),
        ddpg=TrainConfig().ddpg._replace(bc_weight=args.bc_weight, actor_lr=args.actor_lr,
                                         critic_lr=args.critic_lr, gamma=args.gamma))
    if robot is not None:
        rl_stage = args.rl_steps > 0 or bool(args.rl_start)
        if args.prior and rl_stage:
            parser.error('--prior with the RL stage (--rl-steps, --rl-start): the stage does not '
                         'carry the expert prior (doc/rl_n_joints.md)')
        if args.prior is None:
            args.prior = not rl_stage  # the expert prior unless the RL stage follows
        config = robot_config(config, robot.source, robot.name, prior=args.prior)
        if args.residual_scale is not None and not args.prior:
            parser.error('--residual-scale is for the residual of --prior')
        overrides = {k: getattr(args, k) for k in RECIPE_OPTIONS if getattr(args, k) is not None}
        config = dataclasses.replace(config, **overrides)
    elif args.prior:
        parser.error('--prior is for a URDF arm (--robot); the paper arm has no prior')
    elif any(getattr(args, k) is not None for k in RECIPE_OPTIONS):
        parser.error('--residual-scale, --validation, --validation-tv-weight, '
                     '--selection-margin and --joint-selection are for a URDF arm (--robot)')

    def progress(entry):
        if not args.quiet:
            print(json.dumps(entry), flush=True)

    if args.rl_start:
        from nnftsmc_ros.learning.compensator import load_checkpoint
        start, _ = load_checkpoint(args.rl_start)
        result = None
    elif args.rl_steps > 0 and args.warm_steps == 0 and args.ddpg_steps == 0:
        # Pure RL: the stage builds its own untrained actors (its agent options, e.g.
        # --rl-final-init, apply to them).
        start = result = None
    else:
        result = train(config, progress=progress)
        start = result.weights
    rl = None
    if args.rl_steps > 0:
        from nnftsmc_ros.learning.rl import train_rl
        rl_cfg = rl_config_from_args(args, config)
        rl = train_rl(rl_cfg, start=start, progress=progress,
                      wall_offset=result.wall_s if result else 0.0,
                      tick_offset=result.env_ticks if result else 0)
    elif result is None:
        raise SystemExit('train: --rl-start needs --rl-steps > 0')
    if result is None:
        result = _no_first_stage(rl, config)
    words = list(sys.argv[1:] if argv is None else argv)
    meta = {
        'command': 'train ' + ' '.join(words if robot is None else _named_output(words)),
        'config': config_to_dict(config),
        'law': 'ddpg_nnftsmc', 'law_gains': dict(LAW_GAINS),
        'wall_s': result.wall_s, 'env_ticks': result.env_ticks,
        'transitions': result.transitions, 'updates': result.updates,
        'updates_per_s': result.updates / max(result.wall_s, 1e-9),
        'agent_updates_per_s': len(result.agents) * result.updates / max(result.wall_s, 1e-9),
        'timings': result.timings, 'log': result.log,
        'created': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
        'torch': torch.__version__,
        'numerics': state,
    }
    weights = result.weights
    if rl is not None:
        weights = rl.weights
        meta['rl'] = {'config': rl_config_to_dict(rl.config),
                      'start': args.rl_start or ('untrained' if start is None else 'this run'),
                      'log': rl.log, 'wall_s': rl.wall_s,
                      'env_ticks': rl.env_ticks, 'updates': rl.updates}
        meta['wall_s'] = result.wall_s + rl.wall_s
    if not args.no_eval:
        m = evaluate(weights, scenario)
        keys = ('rms_position', 'rms_velocity', 'torque_tv_per_s')
        if scenario is None:
            meta['default_scenario'] = {k: m[k] for k in keys}
        else:
            meta['scenario'] = dict({k: m[k] for k in keys}, name=scenario.name)
            if robot is None:  # a URDF arm's file names no path of this machine
                meta['scenario']['path'] = os.path.abspath(args.scenario)
    if robot is not None:
        meta['robot'] = robot.name
        meta['joint_names'] = list(robot.joint_names)
        meta['law_gains'] = config.law_gains
        timing = {key: meta.pop(key) for key in CLOCK_KEYS if key in meta}
        timing['log_wall_s'] = [entry.pop('wall_s', None) for entry in meta['log']]
        if 'rl' in meta:  # the RL stage's clock too (rl_curves reads it back)
            timing['rl_wall_s'] = meta['rl'].pop('wall_s')
            timing['rl_log_wall_s'] = [e.pop('wall_s', None) for e in meta['rl']['log']]
    save_checkpoint(args.output, weights, meta)
    if robot is not None:
        with open(os.path.splitext(args.output)[0] + '.timing.json', 'w',
                  encoding='utf-8') as f:
            json.dump(timing, f, indent=1, sort_keys=True)
    if args.torch_output:
        torch.save({'agents': [a.state_dict() for a in result.agents],
                    'config': config_to_dict(config)}, args.torch_output)
    summary = {'output': args.output, 'wall_s': round(result.wall_s, 2),
               'updates': result.updates + (rl.updates if rl else 0),
               'updates_per_s': round(result.updates / max(result.wall_s, 1e-9), 1),
               'weights_version': weights.version,
               'numerics': 'pinned' if state['pinned'] else numerics.describe(state)}
    for key in ('default_scenario', 'scenario'):
        if key in meta:
            summary[key] = meta[key]
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
