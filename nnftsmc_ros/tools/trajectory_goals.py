"""
Issue 23's goals for JTC-style trajectories, measured headless (doc/trajectories.md).

``python -m nnftsmc_ros.tools.trajectory_goals [--law ddpg_nnftsmc] [--replacements 100]``

1. tracking: the law's E_s (eq. 34, RMS position error, rad) per joint on
   ``config/scenarios/jtc_quintic.yaml`` (quintic waypoints, then the hold) against its E_s on
   ``paper_default.yaml``: goal at most as large on every joint;
2. the hold: max |q - q_d| per joint from 1 s after the last point to the end of the run:
   goal below 1e-3 rad on every joint;
3. replacements: the reference of :class:`~nnftsmc_ros.arm.joint_trajectory.TrajectoryFollower`
   ticked at the scenario's dt while ``--replacements`` random quintic trajectories arrive
   mid-motion (stamp 0 = now; each a random via point with velocity and acceleration, then
   a random point at rest, over 0.5-2 s): the largest tick-to-tick jump of q_d (rad) and
   dq_d (rad/s) at a replacement tick, against the largest jump at any other tick (within a
   trajectory); the ticks where a trajectory ends and the hold begins are reported apart.

Prints one line per goal and a JSON summary; the exit code is 1 if a goal is not met.
"""

import argparse
import json
import sys

import numpy as np

from .benchmark import run_one
from ..arm.joint_trajectory import Hold, JointLimits, TrajectoryFollower
from ..arm.limits import MAX_VELOCITY
from ..arm.scenario import default_scenario_path, load_scenario
from ..control.state_check import MAX_POSITION
from ..learning.compensator import default_checkpoint_path
from ..names import JOINT_NAMES
from ..package_files import find_shipped_file

#: rad: the hold's steady-state error goal.
HOLD_GOAL = 1e-3
#: s after the last point before the hold counts as steady.
SETTLE = 1.0


def tracking(law, checkpoint):
    """Return {E_s on both scenarios, the hold error, the last point's time}."""
    path = find_shipped_file('config', 'scenarios', 'jtc_quintic.yaml')
    quintic = load_scenario(path)
    paper = load_scenario(default_scenario_path())
    out = {}
    for key, scenario, scenario_path in (('paper_default', paper, default_scenario_path()),
                                         ('jtc_quintic', quintic, path)):
        episode = run_one(scenario, scenario_path, law, checkpoint=checkpoint)
        out[key] = episode.metrics()['rms_position']
        if key == 'jtc_quintic':
            end = quintic.reference.spline.end
            steady = episode.t >= end + SETTLE
            out['hold_from_s'] = end + SETTLE
            out['hold_max_error'] = np.abs(episode.q[steady] - episode.qd[steady]).max(
                axis=0).tolist()
    return out


def replacements(count, dt, seed, joints=JOINT_NAMES):
    """Return the largest q_d / dq_d tick-to-tick jumps at and between replacements."""
    rng = np.random.default_rng(seed)
    n = len(joints)
    follower = TrajectoryFollower(joints, Hold((0.0,) * n),
                                  JointLimits.uniform(n, MAX_POSITION, MAX_VELOCITY),
                                  rate=0.0)
    gaps = rng.integers(int(0.2 / dt), int(1.0 / dt), count)  # ticks between two arrivals
    at = set(np.cumsum(gaps).tolist())
    ticks = int(sum(gaps)) + int(3.0 / dt)
    previous = follower.sample(0.0)
    at_jump, end_jump, within_jump = np.zeros(2), np.zeros(2), np.zeros(2)
    for k in range(1, ticks):
        t = k * dt
        if k in at:
            duration = float(rng.uniform(0.5, 2.0))
            via = (tuple(rng.uniform(-1.5, 1.5, n)), tuple(rng.uniform(-1.0, 1.0, n)),
                   tuple(rng.uniform(-2.0, 2.0, n)), 0.5 * duration)
            rest = (tuple(rng.uniform(-1.5, 1.5, n)), (0.0,) * n, (0.0,) * n, duration)
            follower.submit(joints, [via, rest], None, now=t)
        finished = follower.counters['finished']
        sample = follower.sample(t)
        jump = [np.abs(np.subtract(sample[i], previous[i])).max() for i in (0, 1)]
        target = (at_jump if k in at else end_jump
                  if follower.counters['finished'] != finished else within_jump)
        np.maximum(target, jump, out=target)
        previous = sample
    assert follower.counters['replaced'] + follower.counters['started'] == count
    return {'replacements': count, 'replacement_jump_qd': at_jump[0],
            'replacement_jump_dqd': at_jump[1], 'end_jump_qd': end_jump[0],
            'end_jump_dqd': end_jump[1], 'within_jump_qd': within_jump[0],
            'within_jump_dqd': within_jump[1]}


def main(argv=None):
    """Measure the goals; return 0 if every one is met, else 1."""
    parser = argparse.ArgumentParser(prog='trajectory_goals', description=__doc__.split(
        '\n\n')[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument('--law', default='ddpg_nnftsmc')
    parser.add_argument('--replacements', type=int, default=100)
    parser.add_argument('--seed', type=int, default=0)
    ns = parser.parse_args(argv)
    checkpoint = default_checkpoint_path()
    track = tracking(ns.law, checkpoint)
    jumps = replacements(ns.replacements, load_scenario(default_scenario_path()).dt, ns.seed)
    tracked = all(a <= b for a, b in zip(track['jtc_quintic'], track['paper_default']))
    held = all(e < HOLD_GOAL for e in track['hold_max_error'])
    smooth = (jumps['replacement_jump_qd'] <= jumps['within_jump_qd']
              and jumps['replacement_jump_dqd'] <= jumps['within_jump_dqd'])
    fmt = ' / '.join
    print(f'{ns.law} E_s on jtc_quintic {fmt(f"{v:.4f}" for v in track["jtc_quintic"])} rad, '
          f'on paper_default {fmt(f"{v:.4f}" for v in track["paper_default"])} rad: '
          + ('met' if tracked else 'NOT met'))
    print(f'hold from {track["hold_from_s"]:g} s: max |e| '
          f'{fmt(f"{v:.2e}" for v in track["hold_max_error"])} rad (< {HOLD_GOAL:g}): '
          + ('met' if held else 'NOT met'))
    print(f'{jumps["replacements"]} replacements: largest tick-to-tick jump at a replacement '
          f'q_d {jumps["replacement_jump_qd"]:.3e} rad, dq_d {jumps["replacement_jump_dqd"]:.3e}'
          f' rad/s; at the end of one q_d {jumps["end_jump_qd"]:.3e} rad, dq_d '
          f'{jumps["end_jump_dqd"]:.3e} rad/s; within a trajectory q_d '
          f'{jumps["within_jump_qd"]:.3e} rad, dq_d '
          f'{jumps["within_jump_dqd"]:.3e} rad/s: ' + ('met' if smooth else 'NOT met'))
    print(json.dumps({'law': ns.law, **track, **{k: float(v) for k, v in jumps.items()}}))
    return 0 if tracked and held and smooth else 1


if __name__ == '__main__':
    sys.exit(main())
