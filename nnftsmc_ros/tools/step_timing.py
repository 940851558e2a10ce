"""
``step_timing``: the controller's tick (``ControllerStep.step``) on the scenario's plant.

    python -m nnftsmc_ros.tools.step_timing [--scenario FILE] [--law ddpg_nnftsmc]
        [--ticks 3000] [--repeat 5] [--stub-law] [--checkpoint PATH]

Each tick hands ``ControllerStep.step`` (the controller node's tick logic: the state checks,
the law, the loop-delay watch, the record) the plant's state and, as its effort, the torque
the plant applied over the last step, as arm_sim does in lockstep; then it steps the plant
with the answer.  Printed: the step's thread CPU per tick (us; the plant's step not counted),
median and range of the repeats, and the sha256 of the torques sent (equal for two code
versions that change no number).  ``--stub-law``: the law's compute returns zeros, so the
figure is the step's own cost around the law (doc/speed.md, "Seventh pass").  No ROS.
Absolute imports, so that ``PYTHONPATH=<other tree> python <this file>`` times another
version of the package with the same loop.
"""

import argparse
import array
import hashlib
import statistics
import time

from nnftsmc_ros.arm.scenario import load_scenario, ScenarioError
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
from nnftsmc_ros.control.simulate import build_plant
from nnftsmc_ros.control.step import ControllerStep, load_checkpoint_compensator
from nnftsmc_ros.tools.benchmark import shipped_checkpoint
import numpy as np


def time_steps(scenario, law, ticks, compensator=None, stub_law=False):
    """
    Return (thread CPU of the step per tick in us, sha256 hex of the torques) of one run.

    ``ticks`` ticks of ``law`` (the node's default gains) from the scenario's initial state.
    """
    gains = {name: validate_gains(name) for name in DEFAULT_GAINS}
    step = ControllerStep(scenario, law, gains, compensator)
    if stub_law:
        zeros = (0.0,) * step.n
        step.law.compute = lambda *args: zeros
    plant = build_plant(scenario)
    names = list(step.joint_names)
    digest, effort, cpu = hashlib.sha256(), array.array('d'), 0.0
    for k in range(ticks):
        position = array.array('d', plant.position)  # as a JointState message holds them
        velocity = array.array('d', plant.velocity)
        start = time.thread_time()
        answer = step.step(names, position, velocity, k, effort=effort)
        cpu += time.thread_time() - start
        effort = array.array('d', [float(v) for v in plant.step_joints(answer.tau)])
        digest.update(np.asarray(answer.tau, dtype=np.float64).tobytes())
    return cpu / ticks * 1e6, digest.hexdigest()


def main(argv=None):
    """Print the step's CPU per tick and the torques' hash; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip('`'))
    parser.add_argument('--scenario', default=None, help='scenario YAML (default: paper)')
    parser.add_argument('--law', default='ddpg_nnftsmc', choices=sorted(DEFAULT_GAINS))
    parser.add_argument('--ticks', type=int, default=3000, help='ticks per run')
    parser.add_argument('--repeat', type=int, default=5, help='runs (median printed)')
    parser.add_argument('--stub-law', action='store_true',
                        help="the law's compute returns zeros: the step's own cost")
    parser.add_argument('--checkpoint', default=None,
                        help="ddpg_nnftsmc's checkpoint (default: the arm's shipped one, if any)")
    args = parser.parse_args(argv)
    if args.ticks < 1 or args.repeat < 1:
        parser.error('--ticks and --repeat must be at least 1')
    try:  # a bad scenario, robot model or checkpoint (WeightError is a ValueError)
        scenario = load_scenario(args.scenario)
        compensator = None
        if args.law == 'ddpg_nnftsmc':
            path = args.checkpoint or shipped_checkpoint(scenario)  # None: a = 0
            compensator = load_checkpoint_compensator(scenario, path) if path else None
    except (ScenarioError, ValueError) as exc:
        parser.error(str(exc))
    runs = [time_steps(scenario, args.law, args.ticks, compensator, args.stub_law)
            for _ in range(args.repeat)]
    cpu = [us for us, _ in runs]
    digests = {h for _, h in runs}
    print(f'{args.law}{" (law stubbed)" if args.stub_law else ""}: step thread CPU '
          f'{statistics.median(cpu):.1f} us a tick (median of {args.repeat}, '
          f'{min(cpu):.1f}-{max(cpu):.1f}), {args.ticks} ticks; torques sha256 '
          f'{"/".join(sorted(h[:16] for h in digests))}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
