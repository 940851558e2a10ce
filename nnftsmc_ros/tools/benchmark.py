"""
Benchmark: every control law on a scenario, headless (in-process) or over ROS.

    benchmark --scenario FILE --controllers tsmc,ntsmc,rbf_smc,nnftsmc,ddpg_nnftsmc \
              --output DIR [--ros] [--checkpoint PATH] [--no-figures]

Prints Tables 4-5 with our numbers (beside the paper's on the paper's default scenario
only), chattering, peak torque, reaching times (t_enter: first entry into |s| < 0.01, t_stay:
from when |s| stays below) and timing, per joint (headless: also ticks/s of CPU, the loop
thread's), and writes DIR/results.json, DIR/<controller>.csv (t, q1..qn, dq1..dqn,
tau1..taun, qd1..qdn, dqd1..dqdn; for the paper's arm t,q1,q2,dq1,dq2,tau1,tau2,qd1,qd2,
dqd1,dqd2) and Figures 4-8 as PNG (one panel per joint, titled with the model's joint names
on a URDF arm; the paper arm's figures as before).
The scenario's ``robot:`` picks the arm (absent: the paper's; ur5, panda or a URDF).
A law's CSV left in DIR by an earlier run of a law not run now is removed (results.json
names the laws of the run), so DIR holds one run.
"""

import argparse
import os
import sys

import numpy as np

from ..arm.scenario import default_scenario_path, load_scenario, ScenarioError
from ..control.controllers import LAW_NAMES
from ..control.simulate import build_law, run_episode
from ..learning.compensator import default_checkpoint_path
from ..reporting.report import (is_paper_scenario, results_table, write_figures,
                                write_results)


def load_compensator(path):
    """Return the DDPG compensator stored at ``path`` (None: no compensator, a = 0)."""
    if not path:
        return None
    from ..learning.compensator import load_compensator as load
    return load(path)


def _progress(name):
    def report(k, n):
        if k % 2000 == 0:
            sys.stderr.write(f'\r  {name:>13s} {100.0 * k / n:5.1f}%')
            sys.stderr.flush()
    return report


def run_one(scenario, scenario_path, name, ros=False, checkpoint=None, progress=None):
    """Run one controller on the scenario, headless or over ROS; return the Episode."""
    if ros:
        from ..harness.ros_runner import run_ros_episode
        params = {'checkpoint': checkpoint or ''} if name == 'ddpg_nnftsmc' else None
        return run_ros_episode(scenario_path, name, extra_controller_params=params)
    comp = load_compensator(checkpoint) if name == 'ddpg_nnftsmc' else None
    law = build_law(scenario, name, compensator=comp)
    return run_episode(scenario, law, progress=progress)


def run_benchmark(scenario_path, controllers, output, ros=False, checkpoint=None,
                  figures=True, quiet=False, repeat=1):
    """
    Run the benchmark; return (results dict, episodes dict).

    With ``repeat`` > 1 each controller runs that many times; the time series are identical
    (deterministic), and the timing figures reported are the medians over the repeats.
    """
    scenario = load_scenario(scenario_path)
    os.makedirs(output, exist_ok=True)
    remove_stale_csvs(output, controllers)
    results, episodes = {}, {}
    for name in controllers:
        timings = []
        for _ in range(max(1, int(repeat))):
            episode = run_one(scenario, scenario_path, name, ros, checkpoint,
                              None if quiet else _progress(name))
            m = episode.metrics()
            timings.append((m['ticks_per_second'] or 0.0, m['compute_us_p50'],
                            m['compute_us_p99'], m.get('ticks_per_cpu_second') or 0.0))
        if not quiet:
            sys.stderr.write(f'\r  {name:>13s} done in {episode.wall_s:.2f} s\n')
        episode.write_csv(os.path.join(output, f'{name}.csv'))
        (m['ticks_per_second'], m['compute_us_p50'], m['compute_us_p99'],
         m['ticks_per_cpu_second']) = (float(v) for v in np.median(np.array(timings), axis=0))
        if ros or not m['ticks_per_cpu_second']:
            m['ticks_per_cpu_second'] = None  # over ROS the loop runs in other processes
        m['repeats'] = len(timings)
        results[name] = m
        episodes[name] = episode
    extra = {'mode': 'ros' if ros else 'headless', 'checkpoint': checkpoint}
    if scenario.robot is not None:
        extra['robot'] = scenario.robot.name
        extra['joint_names'] = list(scenario.robot.joint_names)
    write_results(os.path.join(output, 'results.json'), scenario.name, results, extra)
    if figures:
        write_figures(output, episodes, figure_joint_names(scenario))
    return results, episodes


def shipped_checkpoint(scenario):
    """
    Return the shipped checkpoint of the scenario's arm, or None (none shipped for it).

    ``learning.compensator.default_checkpoint_path`` of the robot's name: the paper's arm,
    or a model shipped by name (ur5, panda); a URDF given by its path has none.
    """
    robot = scenario.robot
    if robot is not None and robot.urdf is not None:
        return None
    return default_checkpoint_path(None if robot is None else robot.name)


def figure_joint_names(scenario):
    """Return the joint names the figures title their panels with (None: the paper arm)."""
    return None if scenario.robot is None else list(scenario.robot.joint_names)


def remove_stale_csvs(output, controllers):
    """Remove ``<law>.csv`` of every known law not in ``controllers`` from ``output``."""
    for name in LAW_NAMES:
        path = os.path.join(output, f'{name}.csv')
        if name not in controllers and os.path.isfile(path):
            os.remove(path)


def main(args=None):
    """Parse the command line and run the benchmark (exit 1: a bad file, 2: bad usage)."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='benchmark', description=__doc__.split('\n')[1])
    parser.formatter_class = HelpFormatter
    parser.add_argument('--scenario', default=None,
                        help='scenario YAML (default: config/scenarios/paper_default.yaml)')
    parser.add_argument('--controllers', default=','.join(LAW_NAMES),
                        help=f'comma-separated laws (default: all {len(LAW_NAMES)})')
    parser.add_argument('--output', default='runs/benchmark', help='output directory')
    parser.add_argument('--ros', action='store_true',
                        help='run arm_sim and controller as processes over DDS (lockstep)')
    parser.add_argument('--checkpoint', default='default',
                        help="compensator checkpoint for ddpg_nnftsmc ('default': the one "
                             "shipped for the scenario's arm, checkpoints/ddpg_compensator"
                             "[_<robot>].npz, a = 0 if there is none; 'none': no compensator)")
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    parser.add_argument('--repeat', type=int, default=1,
                        help='runs per controller; timing figures are medians (default 1)')
    ns = parser.parse_args(args)
    controllers = [c.strip() for c in ns.controllers.split(',') if c.strip()]
    unknown = [c for c in controllers if c not in LAW_NAMES]
    if unknown or not controllers:
        parser.error(f'unknown controllers {unknown}; choose from {",".join(LAW_NAMES)}')
    checkpoint = ns.checkpoint
    if checkpoint == 'none':
        checkpoint = None
    elif checkpoint != 'default' and not os.path.isfile(checkpoint):
        sys.stderr.write(f'benchmark: error: checkpoint {checkpoint} does not exist\n')
        return 1
    scenario_path = ns.scenario or default_scenario_path()
    try:
        scenario = load_scenario(scenario_path)  # before any output is written
        if checkpoint == 'default':
            checkpoint = shipped_checkpoint(scenario)
        results, _ = run_benchmark(scenario_path, controllers, ns.output, ns.ros, checkpoint,
                                   not ns.no_figures, repeat=ns.repeat)
    except (ScenarioError, ValueError) as exc:  # a bad scenario, robot model or gain list
        sys.stderr.write(f'benchmark: error: {exc}\n')
        return 1
    print(f'scenario: {scenario_path}')
    if scenario.robot is not None:
        print(f'robot: {scenario.robot.name}, {scenario.n} joints '
              f'({", ".join(scenario.robot.joint_names)})')
    if 'ddpg_nnftsmc' in controllers:
        print(f'ddpg_nnftsmc compensator: {checkpoint or "none (a = 0)"}')
        if checkpoint is None and ns.checkpoint == 'default':
            print('no checkpoint is shipped for this arm: ddpg_nnftsmc ran with a = 0 '
                  '(--checkpoint PATH for one of this arm)')
    paper = is_paper_scenario(scenario)
    if not paper:
        print("not the paper's default scenario: the paper's Tables 4-5 numbers do not apply "
              'and are not shown')
    print(results_table(results, paper=paper))
    cpu = [(name, m['ticks_per_cpu_second']) for name, m in results.items()
           if m.get('ticks_per_cpu_second')]
    if cpu:  # the figure to read on a shared machine (the wall rate measures the other jobs)
        print('ticks/s of CPU (headless loop thread, median of the repeats): '
              + ', '.join(f'{name} {value:.0f}' for name, value in cpu))
    diverged = [n for n, m in results.items() if m.get('diverged_at') is not None]
    if diverged:
        print(f'diverged: {", ".join(diverged)}')
    print(f'wrote {ns.output}/results.json, <controller>.csv'
          + ('' if ns.no_figures else ' and Figures 4-8 (PNG)'))
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
