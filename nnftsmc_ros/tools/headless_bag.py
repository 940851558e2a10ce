"""
``headless_bag``: run one law on a scenario headless and write the run as a bag.

Example::

    python -m nnftsmc_ros.tools.headless_bag --law tsmc --seconds 10 --output runs/bags/tsmc

The bag holds what the ROS graph would have recorded in lockstep: /joint_states (effort =
torque of the previous step), /effort_controller/commands and /reference, per tick
(:func:`nnftsmc_ros.bags.dataset.write_episode_bag`; no rclpy, no DDS), with the times of a
real-time run started now (header stamps: sim time k dt, as arm_sim stamps them).
The scenario's arm (its ``robot:``; the paper arm by default) names the joints.
``ddpg_nnftsmc`` runs with the arm's shipped checkpoint, as bringup and benchmark do (a URDF
arm without one: a = 0, said on stderr), or with
``--checkpoint PATH``; ``--checkpoint untrained`` runs untrained actors (``--seed``), with a
warning, and marks the bag so (``custom_data`` ``nnftsmc_ros.compensator: untrained ...``),
which ``train_from_bags`` warns about.
"""

import argparse
import json
import sys


def main(argv=None):
    """Run, write the bag, print a JSON line; return 0."""
    from nnftsmc_ros.control.controllers import LAW_NAMES
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='headless_bag', description=__doc__.split('\n\n')[0])
    p.formatter_class = HelpFormatter
    p.add_argument('--law', choices=LAW_NAMES, required=True)
    p.add_argument('--scenario', default=None, help='scenario YAML (default paper_default)')
    p.add_argument('--seconds', type=float, default=None, help='default: the scenario')
    p.add_argument('--checkpoint', default=None, metavar='PATH|untrained',
                   help='ddpg_nnftsmc actors (.npz; default: the shipped checkpoint, as '
                   'bringup and benchmark; untrained: untrained actors of --seed)')
    p.add_argument('--seed', type=int, default=0, help='seed of untrained actors')
    p.add_argument('--output', required=True, help='bag directory to create')
    args = p.parse_args(argv)
    from nnftsmc_ros.bags.dataset import LAW_GAINS, write_episode_bag
    from nnftsmc_ros.learning.compensator import ActorWeights, Compensator, load_checkpoint
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.simulate import build_law, run_episode
    from nnftsmc_ros.log_text import describe_checkpoint, UNTRAINED_MARK
    scenario = load_scenario(args.scenario)
    gains = dict(LAW_GAINS) if args.law == 'ddpg_nnftsmc' else None
    law = build_law(scenario, args.law, gains)
    custom = {'nnftsmc_ros.source': 'headless_bag', 'nnftsmc_ros.law': args.law,
              'nnftsmc_ros.scenario': scenario.name}
    if args.law == 'ddpg_nnftsmc':
        if args.checkpoint == UNTRAINED_MARK:
            from nnftsmc_ros.learning.arm_design import scenario_design
            weights = ActorWeights.random(scenario_design(scenario), seed=args.seed)
            custom['nnftsmc_ros.compensator'] = f'{UNTRAINED_MARK} actors (seed {args.seed})'
            sys.stderr.write(f'headless_bag: warning: ddpg_nnftsmc runs UNTRAINED actors (seed '
                             f'{args.seed}), not the shipped checkpoint; a bag of it is poor '
                             'training data (marked as such in its custom_data)\n')
        else:
            from nnftsmc_ros.tools.benchmark import shipped_checkpoint
            robot = scenario.robot.name if scenario.robot is not None else None
            path = args.checkpoint or shipped_checkpoint(scenario)
            if not path and robot is None:
                raise ValueError('no shipped checkpoint found; pass --checkpoint PATH '
                                 '(or --checkpoint untrained)')
            if path:
                weights = load_checkpoint(path)[0]
                custom['nnftsmc_ros.compensator'] = describe_checkpoint(path)
            else:
                weights = None
                custom['nnftsmc_ros.compensator'] = 'none (a = 0)'
                sys.stderr.write(f'headless_bag: note: no shipped checkpoint for {robot}; '
                                 'ddpg_nnftsmc runs with a = 0 (pass --checkpoint PATH)\n')
        if weights is not None:
            law.set_compensator(Compensator(weights))
    steps = None if args.seconds is None else int(round(args.seconds / scenario.dt))
    episode = run_episode(scenario, law, steps=steps)
    names = scenario.robot.joint_names if scenario.robot is not None else None
    counts = write_episode_bag(args.output, episode, custom_data=custom, joint_names=names)
    m = episode.metrics()
    print(json.dumps({'output': args.output, 'law': args.law, 'scenario': scenario.name,
                      'compensator': custom.get('nnftsmc_ros.compensator'),
                      'counts': counts, 'rms_position': m['rms_position'],
                      'diverged_at': m['diverged_at']}), flush=True)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
