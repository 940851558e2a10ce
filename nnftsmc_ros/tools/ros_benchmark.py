"""
Benchmark the ROS graph: lockstep ticks/s through DDS and real-time 1 kHz timeliness.

    python -m nnftsmc_ros.tools.ros_benchmark [--repeat 3] [--law nnftsmc]
        [--duration 10] [--realtime-duration 10] [--only lockstep|realtime] [--json FILE]

Lockstep: arm_sim and controller as two processes (``ros_runner``), the scenario run to
its end; ticks/s = ticks / arm_sim's wall time from state 0 to the end, for several
variants of the levers (executor, QoS depth, message reuse, extra topics).  Real time: the
same two processes with ``mode: realtime``; per period, whether a command answering the last
state arrived before the next step, and the latency from publishing a state to receiving
the first command after it.  Medians over ``--repeat`` runs are reported.
"""

import argparse
import json
import os
import sys
import tempfile

from nnftsmc_ros.core.scenario import default_scenario_path
from nnftsmc_ros.tools.ros_runner import run_ros_episode
import numpy as np
import yaml

#: Lockstep variants: name -> (arm_sim params, controller params).
LOCKSTEP_VARIANTS = {
    'default (events, depth 1, reuse, all topics)': ({}, {}),
    'single-threaded executor': ({'executor': 'single'}, {'executor': 'single'}),
    'qos depth 10': ({'qos_depth': 10}, {'qos_depth': 10}),
    'new messages per tick': ({'reuse_messages': False}, {'reuse_messages': False}),
    'no /reference, no ~/state': ({}, {'publish_reference': False, 'publish_state': False}),
    'naive (single, depth 10, new messages)': (
        {'executor': 'single', 'qos_depth': 10, 'reuse_messages': False},
        {'executor': 'single', 'qos_depth': 10, 'reuse_messages': False}),
}

#: Real-time variants.
REALTIME_VARIANTS = {
    'events executor': ({'mode': 'realtime'}, {}),
    'single-threaded executor': ({'mode': 'realtime', 'executor': 'single'},
                                 {'executor': 'single'}),
}


def scenario_with_duration(duration, folder):
    """Write the default scenario with another duration into ``folder``; return its path."""
    with open(default_scenario_path(), 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    data['duration'] = float(duration)
    path = os.path.join(folder, f'bench_{duration:g}s.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(data, f)
    return path


def bench_lockstep(path, law, repeat, variants=None, log=print):
    """Return {variant: {'ticks_per_second': median, 'runs': [...]}}."""
    out = {}
    for name, (sim, ctl) in (variants or LOCKSTEP_VARIANTS).items():
        runs = []
        for _ in range(repeat):
            ep = run_ros_episode(path, law, extra_sim_params=sim, extra_controller_params=ctl,
                                 timeout=600.0)
            runs.append(ep.extra['ticks_per_second'])
        out[name] = {'ticks_per_second': float(np.median(runs)), 'runs': runs}
        log(f'  lockstep {name:45s} {out[name]["ticks_per_second"]:8.0f} ticks/s  '
            f'(runs: {", ".join(f"{r:.0f}" for r in runs)})')
    return out


def realtime_stats(rt):
    """Return on-time share and latency percentiles (ms) from arm_sim's realtime rows."""
    on_time = rt[:, 0]
    latency = rt[:, 1][np.isfinite(rt[:, 1])] * 1e3
    stats = {'periods': int(len(rt)), 'on_time_share': float(np.mean(on_time == 1.0)),
             'watchdog_periods': int(np.sum(rt[:, 2] == 1.0))}
    if len(latency):
        stats.update(latency_ms_p50=float(np.percentile(latency, 50)),
                     latency_ms_p99=float(np.percentile(latency, 99)),
                     latency_ms_max=float(np.max(latency)))
    return stats


def bench_realtime(path, law, repeat, variants=None, log=print):
    """Return {variant: median stats over the runs, plus the runs}."""
    out = {}
    for name, (sim, ctl) in (variants or REALTIME_VARIANTS).items():
        runs = []
        for _ in range(repeat):
            ep = run_ros_episode(path, law, extra_sim_params=sim, extra_controller_params=ctl,
                                 timeout=600.0)
            stats = realtime_stats(ep.extra['realtime'])
            stats['sim_counters'] = ep.extra['sim_counters']
            stats['steps_per_second'] = ep.extra['ticks_per_second']
            runs.append(stats)
        keys = ('on_time_share', 'latency_ms_p50', 'latency_ms_p99', 'latency_ms_max',
                'steps_per_second')
        med = {k: float(np.median([r[k] for r in runs if k in r])) for k in keys}
        out[name] = dict(med, runs=runs)
        log(f'  realtime {name:26s} on time {100 * med["on_time_share"]:6.2f}%  latency p50 '
            f'{med["latency_ms_p50"]:.3f} ms  p99 {med["latency_ms_p99"]:.3f} ms  max '
            f'{med["latency_ms_max"]:.3f} ms  ({med["steps_per_second"]:.0f} steps/s)')
    return out


def main(args=None):
    """Run the ROS benchmarks and print (and optionally write) the numbers."""
    parser = argparse.ArgumentParser(prog='ros_benchmark', description=__doc__.split('\n')[1])
    parser.add_argument('--repeat', type=int, default=3, help='runs per variant (median)')
    parser.add_argument('--law', default='nnftsmc', help='control law (default nnftsmc)')
    parser.add_argument('--duration', type=float, default=10.0, help='lockstep run, sim s')
    parser.add_argument('--realtime-duration', type=float, default=10.0,
                        help='real-time run, s')
    parser.add_argument('--only', choices=('lockstep', 'realtime'), default=None)
    parser.add_argument('--json', default=None, help='also write the results here')
    ns = parser.parse_args(args)
    results = {'law': ns.law, 'repeat': ns.repeat, 'cpus': os.cpu_count()}
    with tempfile.TemporaryDirectory(prefix='nnftsmc_ros_bench_') as folder:
        if ns.only in (None, 'lockstep'):
            path = scenario_with_duration(ns.duration, folder)
            print(f'lockstep, {ns.law}, {ns.duration:g} s at dt 1 ms, median of {ns.repeat}:')
            results['lockstep'] = bench_lockstep(path, ns.law, ns.repeat)
        if ns.only in (None, 'realtime'):
            path = scenario_with_duration(ns.realtime_duration, folder)
            print(f'realtime 1 kHz, {ns.law}, {ns.realtime_duration:g} s, median of '
                  f'{ns.repeat}:')
            results['realtime'] = bench_realtime(path, ns.law, ns.repeat)
    if ns.json:
        with open(ns.json, 'w', encoding='utf-8') as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
