"""
What a simulated arm-step costs for training rollouts (issue 22 section 4), printed as a table.

``python -m nnftsmc_ros.arm.rollout_timing [--robot panda] [--steps 200]`` times, per arm-step
(one RK4 step of one arm at dt = 1 ms, zero torque on a moving arm), the options installed
here: one :class:`.robot_plant.RobotPlant` stepped in a Python loop, a
:class:`.robot_plant.BatchRobotPlant` of K arms of one true model (``pin.abaInParallel``, one
thread, RK4 arithmetic vectorised) and of K different payloads (an ABA call per arm), the floor
of four bare ``pin.aba`` calls, the pinocchio calls of one headless control tick (the plant's
four ABA, the law's CRBA and non-linear effects: the floor of the tick, doc/speed.md), and
today's numpy ``BatchPlant`` of the paper's arm for comparison.  MuJoCo and batched
rigid-body libraries (adam-robotics, MJX) are not installed.  Each figure is the best of
``--repeats`` runs, in wall time and in the process's CPU time (on a loaded machine wall time
includes the waits for a core: the load average is printed beside them).
"""

import argparse
import os
import time

import numpy as np


def _best(fn, repeats):
    """Return the best (wall, CPU) seconds of ``repeats`` runs of ``fn``."""
    wall = cpu = float('inf')
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    return np.array([wall, cpu])


def measure(robot='panda', steps=200, repeats=3, batch_sizes=(1, 16, 64, 256)):
    """Return [(option, (wall, CPU) microseconds per arm-step)] for ``robot``."""
    import pinocchio as pin
    from .dynamics import ArmParameters, BatchPlant
    from .robot_plant import BatchRobotPlant, RobotPlant, RobotPlantParameters
    from .urdf_model import UrdfModel
    model = UrdfModel.load(robot)
    params = RobotPlantParameters(payload_mass=1.0, disturbance_amplitude=1.0)
    q0, dq0 = model.neutral() + 0.2, np.linspace(-0.5, 0.5, model.n)
    rows = []
    plant = RobotPlant(model, params)
    zero = np.zeros(model.n)

    def single():
        plant.reset(q0, dq0)
        for _ in range(steps):
            plant.step_joints(zero)
    rows.append(('RobotPlant.step_joints, one arm', _best(single, repeats) / steps))
    cases = [(f'BatchRobotPlant, K = {k}, one model', [params] * k) for k in batch_sizes]
    cases.append(('BatchRobotPlant, K = 64, 64 payloads (loop)',
                  [RobotPlantParameters(payload_mass=0.05 * i, disturbance_amplitude=1.0)
                   for i in range(64)]))
    for name, arms in cases:
        batch = BatchRobotPlant(model, arms)
        k = len(arms)
        tau = np.zeros((k, model.n))

        def batched():
            batch.reset(np.tile(q0, (k, 1)), np.tile(dq0, (k, 1)))
            for _ in range(steps):
                batch.step(tau)
        rows.append((name, _best(batched, repeats) / (steps * k)))
    m, d = model.model, model.data

    def floor():
        for _ in range(steps):
            for _ in range(4):
                pin.aba(m, d, q0, dq0, zero)
    rows.append(('4 bare pin.aba calls (floor)', _best(floor, repeats) / steps))

    def tick_floor():
        for _ in range(steps):
            for _ in range(4):
                pin.aba(m, d, q0, dq0, zero)
            pin.crba(m, d, q0)
            pin.nonLinearEffects(m, d, q0, dq0)
    rows.append(("4 ABA + CRBA + NLE (a headless tick's pinocchio calls)",
                 _best(tick_floor, repeats) / steps))
    k = 256
    paper = BatchPlant([ArmParameters()] * k)
    tau2 = np.zeros((k, 2))

    def paper_batch():
        for _ in range(steps):
            paper.step(tau2)
    rows.append((f'paper arm numpy BatchPlant, K = {k} (today)',
                 _best(paper_batch, repeats) / (steps * k)))
    return [(name, tuple(seconds * 1e6)) for name, seconds in rows]


def main(argv=None):
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--robot', default='panda')
    parser.add_argument('--steps', type=int, default=200)
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args(argv)
    rows = measure(args.robot, args.steps, args.repeats)
    print(f'{args.robot}: microseconds per arm-step, wall and CPU (load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)')
    for name, (wall, cpu) in rows:
        print(f'  {name:56s} wall {wall:8.2f} us  CPU {cpu:8.2f} us  '
              f'{1e6 / cpu:8.0f} arm-steps/s of CPU')


if __name__ == '__main__':
    main()
