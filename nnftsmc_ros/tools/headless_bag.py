"""
``headless_bag``: run one law on a scenario headless and write the run as a bag.

Example::

    python -m nnftsmc_ros.tools.headless_bag --law tsmc --seconds 10 --output runs/bags/tsmc

The bag holds what the ROS graph would have recorded in lockstep: /joint_states (effort =
torque of the previous step), /effort_controller/commands and /reference, per tick
(:func:`nnftsmc_ros.bags.dataset.write_episode_bag`; no rclpy, no DDS).
``ddpg_nnftsmc`` runs with ``--checkpoint`` or, by default, untrained actors (seed 0).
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
    p.add_argument('--checkpoint', default=None, help='ddpg_nnftsmc actors (.npz)')
    p.add_argument('--seed', type=int, default=0, help='seed of untrained actors')
    p.add_argument('--output', required=True, help='bag directory to create')
    args = p.parse_args(argv)
    from nnftsmc_ros.bags.dataset import LAW_GAINS, write_episode_bag
    from nnftsmc_ros.learning.compensator import ActorWeights, Compensator, load_checkpoint
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.simulate import build_law, run_episode
    scenario = load_scenario(args.scenario)
    gains = dict(LAW_GAINS) if args.law == 'ddpg_nnftsmc' else None
    law = build_law(scenario, args.law, gains)
    if args.law == 'ddpg_nnftsmc':
        weights = (load_checkpoint(args.checkpoint)[0] if args.checkpoint
                   else ActorWeights.random(seed=args.seed))
        law.set_compensator(Compensator(weights))
    steps = None if args.seconds is None else int(round(args.seconds / scenario.dt))
    episode = run_episode(scenario, law, steps=steps)
    counts = write_episode_bag(args.output, episode)
    m = episode.metrics()
    print(json.dumps({'output': args.output, 'law': args.law, 'scenario': scenario.name,
                      'counts': counts, 'rms_position': m['rms_position'],
                      'diverged_at': m['diverged_at']}), flush=True)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
