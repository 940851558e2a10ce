"""
Benchmark the ROS graph: lockstep ticks/s through DDS and real-time 1 kHz timeliness.

    python -m nnftsmc_ros.tools.ros_benchmark [--repeat 3] [--law nnftsmc]
        [--duration 10] [--realtime-duration 10] [--only lockstep|realtime] [--json FILE]
        [--variants 'FIFO,affinity']   # only the variants whose name contains one of these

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

from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.controllers import LAW_NAMES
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
    'loop thread, events executor': ({'mode': 'realtime'}, {}),
    'rclpy timer, events executor': ({'mode': 'realtime', 'realtime_loop': 'timer'}, {}),
    'loop thread, single-threaded': ({'mode': 'realtime', 'executor': 'single'},
                                     {'executor': 'single'}),
    'loop thread, no /reference, no ~/state': (
        {'mode': 'realtime'}, {'publish_reference': False, 'publish_state': False}),
    'busy-wait last 0.2 ms': ({'mode': 'realtime', 'realtime_spin': 0.0002}, {}),
    'SCHED_FIFO 50 (both nodes)': ({'mode': 'realtime', 'realtime_priority': 50},
                                   {'realtime_priority': 50}),
    'CPU affinity sim 0 / controller 1': ({'mode': 'realtime', 'cpu_affinity': [0]},
                                          {'cpu_affinity': [1]}),
    'gc disabled (both nodes)': ({'mode': 'realtime', 'gc_disable': True},
                                 {'gc_disable': True}),
    'FIFO 50 + affinity sim 0 / controller 1': (
        {'mode': 'realtime', 'realtime_priority': 50, 'cpu_affinity': [0]},
        {'realtime_priority': 50, 'cpu_affinity': [1]}),
    'all: busy-wait, FIFO, gc off, no extra topics': (
        {'mode': 'realtime', 'realtime_spin': 0.0002, 'realtime_priority': 50,
         'gc_disable': True},
        {'realtime_priority': 50, 'gc_disable': True, 'publish_reference': False,
         'publish_state': False}),
}


def scenario_with_duration(duration, folder, source=None):
    """Write ``source`` (default: the default scenario) with another duration; return it."""
    with open(source or default_scenario_path(), 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    data['duration'] = float(duration)
    path = os.path.join(folder, f'bench_{duration:g}s.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(data, f)
    return path


def paired_latency(ep):
    """
    Return per tick k: (state-to-command latency s, command on time) from the two records.

    arm_sim stamps (steady clock) the publication of state k, the start of step k and the
    arrival of every command; the controller stamps the sending of the command answering
    state k.  Command k's arrival is the first arrival at or after that send time; it is on
    time when it came before step k began.  A state never answered (dropped, or skipped by
    a catch-up) counts as late with no latency.
    """
    n = len(ep.t)
    times = ep.extra['sim_times']
    published, stepped = times[:n, 0], times[:n, 1]
    sent = ep.extra['controller_sent'][:n]
    arrivals = ep.extra['arrivals']
    idx = np.searchsorted(arrivals, np.nan_to_num(sent, nan=np.inf))
    ok = np.isfinite(sent) & (idx < len(arrivals))
    arrived = np.full(n, np.nan)
    arrived[ok] = arrivals[idx[ok]]
    latency = arrived - published
    on_time = np.isfinite(latency) & (arrived <= stepped)
    return latency, on_time


def _percentiles(latency_s):
    ms = latency_s[np.isfinite(latency_s)] * 1e3
    if not len(ms):
        return {}
    return {'latency_ms_p50': float(np.percentile(ms, 50)),
            'latency_ms_p99': float(np.percentile(ms, 99)), 'latency_ms_max': float(ms.max())}


def bench_lockstep(path, law, repeat, variants=None, log=print):
    """Return {variant: {'ticks_per_second': median, 'runs': [...]}}; runs interleaved."""
    variants = variants or LOCKSTEP_VARIANTS
    runs = {name: [] for name in variants}
    latency = {name: [] for name in variants}
    for _ in range(repeat):  # round robin, so that a change of machine load hits all alike
        for name, (sim, ctl) in variants.items():
            ep = run_ros_episode(path, law, extra_sim_params=sim, extra_controller_params=ctl,
                                 timeout=600.0)
            runs[name].append(ep.extra['ticks_per_second'])
            latency[name].append(_percentiles(paired_latency(ep)[0]))
    out = {}
    for name in variants:
        med = {k: float(np.median([r[k] for r in latency[name]]))
               for k in ('latency_ms_p50', 'latency_ms_p99', 'latency_ms_max')}
        out[name] = dict(med, ticks_per_second=float(np.median(runs[name])), runs=runs[name])
        log(f'  lockstep {name:45s} {out[name]["ticks_per_second"]:6.0f} ticks/s  (runs: '
            f'{", ".join(f"{r:.0f}" for r in runs[name])}); round trip p50 '
            f'{med["latency_ms_p50"]:.3f} ms, p99 {med["latency_ms_p99"]:.3f} ms')
    return out


def realtime_stats(ep):
    """Return on-time share and latency percentiles (ms) of a real-time episode."""
    latency, on_time = paired_latency(ep)
    rt = ep.extra['realtime']
    stats = {'periods': int(len(on_time)), 'on_time_share': float(np.mean(on_time)),
             'on_time_share_sim_view': float(np.mean(rt[:, 0] == 1.0)),
             'watchdog_periods': int(np.sum(rt[:, 2] == 1.0)),
             'steps_per_second': ep.extra['ticks_per_second']}
    stats.update(_percentiles(latency))
    return stats


def bench_realtime(path, law, repeat, variants=None, log=print):
    """Return {variant: median stats over the runs, plus the runs}; runs interleaved."""
    variants = variants or REALTIME_VARIANTS
    runs = {name: [] for name in variants}
    for _ in range(repeat):
        for name, (sim, ctl) in variants.items():
            ep = run_ros_episode(path, law, extra_sim_params=sim, extra_controller_params=ctl,
                                 timeout=600.0)
            stats = realtime_stats(ep)
            stats['sim_counters'] = ep.extra['sim_counters']
            runs[name].append(stats)
    out = {}
    keys = ('on_time_share', 'on_time_share_sim_view', 'latency_ms_p50', 'latency_ms_p99',
            'latency_ms_max', 'steps_per_second')
    for name in variants:
        med = {k: float(np.median([r[k] for r in runs[name] if k in r])) for k in keys}
        out[name] = dict(med, runs=runs[name])
        log(f'  realtime {name:40s} on time {100 * med["on_time_share"]:6.2f}%  latency p50 '
            f'{med["latency_ms_p50"]:.3f} ms  p99 {med["latency_ms_p99"]:.3f} ms  max '
            f'{med["latency_ms_max"]:.3f} ms  ({med["steps_per_second"]:.0f} steps/s; runs '
            + ', '.join(f'{100 * r["on_time_share"]:.2f}%' for r in runs[name]) + ')')
    return out


def _select(variants, spec):
    if not spec:
        return variants
    keys = [k.strip() for k in spec.split(',') if k.strip()]
    return {name: v for name, v in variants.items() if any(k in name for k in keys)} or None


def main(args=None):
    """Run the ROS benchmarks and print (and optionally write) the numbers."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='ros_benchmark', description=__doc__.split('\n')[1])
    parser.formatter_class = HelpFormatter
    parser.add_argument('--repeat', type=int, default=3, help='runs per variant (median)')
    parser.add_argument('--law', default='nnftsmc', choices=LAW_NAMES, help='control law')
    parser.add_argument('--scenario', default=None, metavar='FILE',
                        help='scenario YAML, run for --duration / --realtime-duration '
                        '(default: paper_default)')
    parser.add_argument('--duration', type=float, default=10.0, help='lockstep run, sim s')
    parser.add_argument('--realtime-duration', type=float, default=10.0,
                        help='real-time run, s')
    parser.add_argument('--only', choices=('lockstep', 'realtime'), default=None)
    parser.add_argument('--json', default=None, help='also write the results here')
    parser.add_argument('--variants', default=None,
                        help='comma-separated substrings: only the variants whose name '
                        'contains one of them')
    ns = parser.parse_args(args)
    if ns.scenario:
        load_scenario(ns.scenario)  # a bad file fails now, not in the first run
    results = {'law': ns.law, 'repeat': ns.repeat, 'cpus': os.cpu_count(),
               'load_average_before': os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix='nnftsmc_ros_bench_') as folder:
        if ns.only in (None, 'lockstep'):
            path = scenario_with_duration(ns.duration, folder, ns.scenario)
            print(f'lockstep, {ns.law}, {ns.duration:g} s at dt 1 ms, median of {ns.repeat}:')
            results['lockstep'] = bench_lockstep(path, ns.law, ns.repeat,
                                                 _select(LOCKSTEP_VARIANTS, ns.variants))
        if ns.only in (None, 'realtime'):
            path = scenario_with_duration(ns.realtime_duration, folder, ns.scenario)
            print(f'realtime 1 kHz, {ns.law}, {ns.realtime_duration:g} s, median of '
                  f'{ns.repeat}:')
            results['realtime'] = bench_realtime(path, ns.law, ns.repeat,
                                                 _select(REALTIME_VARIANTS, ns.variants))
    results['load_average_after'] = os.getloadavg()
    print(f'load average before {results["load_average_before"][0]:.2f}, after '
          f'{results["load_average_after"][0]:.2f}')
    if ns.json:
        with open(ns.json, 'w', encoding='utf-8') as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
