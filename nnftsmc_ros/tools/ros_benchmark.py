"""
Benchmark the ROS graph: lockstep ticks/s and real-time 1 kHz timeliness, per variant.

    python -m nnftsmc_ros.tools.ros_benchmark [--repeat 3] [--law nnftsmc]
        [--duration 10] [--realtime-duration 10] [--only lockstep|realtime] [--json FILE]
        [--variants 'FIFO|composed:']  # only the variants whose name contains one of these
        [--report DIR]                 # latency report: histograms (PNG), latency.md
        [--checkpoint default|none|PATH] [--cpu]

Lockstep: arm_sim and controller as two processes (``ros_runner``), or as nodes of one
``composed`` process (variants named ``composed ...``), the scenario run to its end;
ticks/s = ticks / arm_sim's wall time from state 0 to the end, for several variants of the
levers (executor, QoS depth, message reuse, extra topics, intra-process delivery).  Real
time: the same graphs with ``mode: realtime``; per period, the latency from publishing state
k to receiving the command computed from it, and whether it came before step k (on time:
:mod:`nnftsmc_ros.reporting.latency`).  Medians over ``--repeat`` runs are reported, with the
cyclictest-style numbers (p50 / p99 / p99.9 / max, on-time share, longest run of late
periods) and, with ``--report``, a log-scale histogram per mode.

ddpg_nnftsmc runs with the checkpoint shipped for the scenario's arm (``--checkpoint``, as
``benchmark``; ``none``: a = 0).  ``--cpu`` also gives each lockstep variant's CPU time per
tick: the CPU seconds (user + system) of the graph's processes (arm_sim and controller, or
the one ``composed``), from the run of ``--duration`` s minus a run of 1 s of the same
variant (start-up and shutdown cancel), divided by the difference in ticks.  On a loaded
machine the wall rate measures the machine's other jobs; the CPU per tick measures the code
(its inverse, ticks/s of CPU, is what an idle core would give at most).
"""

import argparse
import json
import os
import sys
import tempfile

from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.harness.ros_runner import run_ros_episode
from nnftsmc_ros.reporting.latency import (format_stats, latency_stats, median_stats,
                                           plot_histograms)
from nnftsmc_ros.reporting.report import write_json
import numpy as np
import yaml

#: Lockstep variants: name -> (arm_sim params, controller params[, composed]); ``composed``:
#: run_ros_episode's option (True: one process, intra-process delivery; a list: options).
LOCKSTEP_VARIANTS = {
    'default (events, depth 1, reuse, all topics)': ({}, {}),
    'single-threaded executor': ({'executor': 'single'}, {'executor': 'single'}),
    'qos depth 10': ({'qos_depth': 10}, {'qos_depth': 10}),
    'new messages per tick': ({'reuse_messages': False}, {'reuse_messages': False}),
    'no /reference, no ~/state': ({}, {'publish_reference': False, 'publish_state': False}),
    'naive (single, depth 10, new messages)': (
        {'executor': 'single', 'qos_depth': 10, 'reuse_messages': False},
        {'executor': 'single', 'qos_depth': 10, 'reuse_messages': False}),
    'FIFO 50 + affinity sim 0 / controller 1': (
        {'realtime_priority': 50, 'cpu_affinity': [0]},
        {'realtime_priority': 50, 'cpu_affinity': [1]}),
    'composed (one process, intra-process delivery)': ({}, {}, True),
    'composed, intra-process, FIFO 50, gc off': (
        {'realtime_priority': 50, 'gc_disable': True}, {}, True),
    'composed, over DDS (--no-intra-process)': ({}, {}, ['--no-intra-process']),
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
    # One process: the nodes of ``composed``.  The timer loop runs the whole period (step,
    # state out, law, command in) in the executor thread, read -> update -> write.
    'composed: timer loop, intra-process': ({'mode': 'realtime', 'realtime_loop': 'timer'},
                                            {}, True),
    'composed: timer loop, intra-process, FIFO 50, gc off': (
        {'mode': 'realtime', 'realtime_loop': 'timer', 'realtime_priority': 50,
         'gc_disable': True}, {}, True),
    'composed: loop thread, intra-process, FIFO 50': (
        {'mode': 'realtime', 'realtime_priority': 50}, {}, True),
    'composed: timer loop over DDS, FIFO 50, gc off': (
        {'mode': 'realtime', 'realtime_loop': 'timer', 'realtime_priority': 50,
         'gc_disable': True}, {}, ['--no-intra-process']),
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


def _children_cpu():
    """Return the CPU seconds (user + system) of this process's finished children."""
    import resource
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(path, law, variant, checkpoint=None):
    """Run one episode of ``variant``; return (Episode, CPU s of its processes)."""
    sim, ctl = variant[0], dict(variant[1])
    if checkpoint and law == 'ddpg_nnftsmc':
        ctl.setdefault('checkpoint', checkpoint)
    composed = variant[2] if len(variant) > 2 else False
    cpu = _children_cpu()
    ep = run_ros_episode(path, law, extra_sim_params=sim, extra_controller_params=ctl,
                         timeout=600.0, composed=composed)
    return ep, _children_cpu() - cpu


def _load():
    try:
        with open('/proc/loadavg', 'r', encoding='utf-8') as f:
            return float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return float('nan')


def bench_lockstep(path, law, repeat, variants=None, log=print, latencies=None,
                   checkpoint=None, short_path=None):
    """
    Return {variant: {'ticks_per_second': median, 'runs': [...], latency medians}}.

    Runs interleaved (round robin, so that a change of machine load hits all alike); the
    load average (1 min) at the start of each run is kept with it.  ``latencies``: a dict
    that receives {variant: [round-trip latency arrays (s)]} for the report.  With
    ``short_path`` (the scenario cut short) each run is paired with a short one and
    ``cpu_us_per_tick`` (median) is (CPU s long - CPU s short) / (ticks long - ticks short).
    """
    variants = variants or LOCKSTEP_VARIANTS
    runs = {name: [] for name in variants}
    stats = {name: [] for name in variants}
    for _ in range(repeat):
        for name, variant in variants.items():
            load = _load()
            ep, cpu = _run(path, law, variant, checkpoint)
            latency = paired_latency(ep)[0]
            runs[name].append(ep.extra['ticks_per_second'])
            run = dict(latency_stats(latency), load_average=load,
                       ticks_per_second=ep.extra['ticks_per_second'], cpu_s=cpu)
            if short_path is not None:
                short, short_cpu = _run(short_path, law, variant, checkpoint)
                ticks = len(ep.t) - len(short.t)
                run['cpu_us_per_tick'] = (cpu - short_cpu) / ticks * 1e6 if ticks > 0 else \
                    float('nan')
            stats[name].append(run)
            if latencies is not None:
                latencies.setdefault(name, []).append(latency)
    out = {}
    for name in variants:
        med = median_stats(stats[name])
        out[name] = dict(med, ticks_per_second=float(np.median(runs[name])), runs=runs[name],
                         run_stats=stats[name])
        loads = ', '.join(f'{r["load_average"]:.1f}' for r in stats[name])
        cpu = ''
        if short_path is not None:
            per_tick = [r['cpu_us_per_tick'] for r in stats[name]]
            out[name]['cpu_us_per_tick'] = us = float(np.median(per_tick))
            cpu = (f'; CPU {us:.0f} us per tick ({1e6 / us:.0f} ticks/s of CPU; runs '
                   + ', '.join(f'{v:.0f}' for v in per_tick) + ' us)')
        log(f'  lockstep {name:48s} {out[name]["ticks_per_second"]:6.0f} ticks/s  (runs: '
            f'{", ".join(f"{r:.0f}" for r in runs[name])}; load {loads}); round trip p50 '
            f'{med.get("latency_ms_p50", float("nan")):.3f} ms, p99 '
            f'{med.get("latency_ms_p99", float("nan")):.3f} ms' + cpu)
    return out


def realtime_stats(ep):
    """Return the cyclictest-style statistics of a real-time episode (reporting/latency)."""
    latency, on_time = paired_latency(ep)
    rt = ep.extra['realtime']
    stats = latency_stats(latency, on_time)
    stats.update({'on_time_share_sim_view': float(np.mean(rt[:, 0] == 1.0)),
                  'watchdog_periods': int(np.sum(rt[:, 2] == 1.0)),
                  'steps_per_second': ep.extra['ticks_per_second']})
    return stats


def bench_realtime(path, law, repeat, variants=None, log=print, latencies=None,
                   checkpoint=None):
    """Return {variant: median stats over the runs, plus the runs}; runs interleaved."""
    variants = variants or REALTIME_VARIANTS
    runs = {name: [] for name in variants}
    for _ in range(repeat):
        for name, variant in variants.items():
            load = _load()
            ep = _run(path, law, variant, checkpoint)[0]
            stats = realtime_stats(ep)
            stats['load_average'] = load
            stats['sim_counters'] = ep.extra['sim_counters']
            runs[name].append(stats)
            if latencies is not None:
                latencies.setdefault(name, []).append(paired_latency(ep)[0])
    out = {}
    for name in variants:
        med = median_stats(runs[name])
        out[name] = dict(med, runs=runs[name])
        log(f'  realtime {name:52s} on time {100 * med["on_time_share"]:7.3f}%  latency p50 '
            f'{med["latency_ms_p50"]:.3f} ms  p99 {med["latency_ms_p99"]:.3f} ms  p99.9 '
            f'{med["latency_ms_p99_9"]:.3f} ms  max {med["latency_ms_max"]:.3f} ms  longest '
            f'late run {med["longest_late_run"]:g} (worst {med["longest_late_run_worst"]})  '
            f'({med["steps_per_second"]:.0f} steps/s; runs '
            + ', '.join(f'{100 * r["on_time_share"]:.2f}% at load {r["load_average"]:.1f}'
                        for r in runs[name]) + ')')
    return out


#: The floor: a bare Python loop sleeping to each 1 ms period (cyclictest's measurement, no
#: ROS), in a process of its own; prints its wake-up latencies (s) as JSON.
FLOOR_CODE = """
import json, os, sys, time
priority, seconds, dt = int(sys.argv[1]), float(sys.argv[2]), 0.001
if priority > 0:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
start = time.monotonic() + 0.01
late = []
for k in range(int(seconds / dt)):
    target = start + k * dt
    delay = target - time.monotonic()
    if delay > 0.0:
        time.sleep(delay)
    late.append(time.monotonic() - target)
print(json.dumps(late))
"""


def bench_floor(seconds, repeat, priorities=(0, 50), log=print, latencies=None):
    """
    Return {name: median stats} of the bare sleeping loop (:data:`FLOOR_CODE`) per priority.

    Latency = how late the loop woke up for its period; a period is on time when it woke up
    less than one period late (else a real-time loop would have had to catch up).  This is
    what the machine gives any 1 kHz loop here, whatever the ROS code does.
    """
    import subprocess
    out = {}
    for priority in priorities:
        name = f'bare sleep loop, {"SCHED_FIFO " + str(priority) if priority else "normal"}'
        runs = []
        for _ in range(repeat):
            load = _load()
            done = subprocess.run([sys.executable, '-c', FLOOR_CODE, str(priority),
                                   str(seconds)], capture_output=True, text=True, check=True,
                                  timeout=seconds + 60.0)
            late = np.array(json.loads(done.stdout))
            runs.append(dict(latency_stats(late, dt=0.001), load_average=load))
            if latencies is not None:
                latencies.setdefault(name, []).append(late)
        out[name] = dict(median_stats(runs), runs=runs)
        log('  floor    ' + format_stats(name, out[name]) + '  (load '
            + ', '.join(f'{r["load_average"]:.1f}' for r in runs) + ')')
    return out


def write_report(folder, results, latencies, dt=0.001):
    """
    Write the latency report into ``folder``; return the paths written.

    ``latency_realtime.png`` and ``latency_lockstep.png``: the per-period latency histograms
    of every variant run (all runs pooled), log-scale counts, the period marked;
    ``latency.md``: one cyclictest-style line per variant (medians over the runs).
    """
    os.makedirs(folder, exist_ok=True)
    written = []
    lines = ['# Per-period latency (medians over the runs)', '']
    for mode, title in (('realtime', 'Real time 1 kHz'), ('lockstep', 'Lockstep round trip'),
                        ('floor', 'Bare 1 kHz sleep loop (wake-up lateness)')):
        if mode not in results:
            continue
        lines += [f'## {title}', '']
        for name, stats in results[mode].items():
            stats = {k: v for k, v in stats.items() if k not in ('runs', 'run_stats')}
            line = format_stats(name, stats)
            if 'ticks_per_second' in stats:
                line += f'; {stats["ticks_per_second"]:.0f} ticks/s'
            lines.append(f'- {line}')
        lines.append('')
        pooled = {name: np.concatenate(arrays) for name, arrays in latencies.get(mode, {}).items()
                  if arrays}
        if pooled:
            path = os.path.join(folder, f'latency_{mode}.png')
            plot_histograms(pooled, path, dt=dt if mode != 'lockstep' else None,
                            title=f'{title}: latency state -> command, all runs')
            written.append(path)
    path = os.path.join(folder, 'latency.md')
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines))
    written.append(path)
    return written


def _select(variants, spec):
    if not spec:
        return variants
    # '|' separates the keys when given (names hold commas), else ','.
    keys = [k.strip() for k in spec.split('|' if '|' in spec else ',') if k.strip()]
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
                        help='substrings separated by | (or by commas when there is no |): '
                        'only the variants whose name contains one of them')
    parser.add_argument('--floor', action='store_true',
                        help='also measure the floor: a bare 1 kHz sleep loop (no ROS), '
                        'normal and SCHED_FIFO 50, for --realtime-duration s')
    parser.add_argument('--report', default=None, metavar='DIR',
                        help='write the latency report (histograms, latency.md) here')
    parser.add_argument('--checkpoint', default='default',
                        help="ddpg_nnftsmc's checkpoint ('default': the one shipped for the "
                        "scenario's arm, a = 0 if there is none; 'none': a = 0)")
    parser.add_argument('--cpu', action='store_true',
                        help='also the CPU time per lockstep tick (each run paired with a '
                        '1 s run of the same variant)')
    ns = parser.parse_args(args)
    scenario = load_scenario(ns.scenario or default_scenario_path())  # a bad file fails now
    checkpoint = ns.checkpoint
    if checkpoint == 'default':
        from nnftsmc_ros.tools.benchmark import shipped_checkpoint
        checkpoint = shipped_checkpoint(scenario)
    elif checkpoint == 'none':
        checkpoint = None
    elif not os.path.isfile(checkpoint):
        parser.error(f'checkpoint {checkpoint} does not exist')
    if ns.law == 'ddpg_nnftsmc':
        print(f'ddpg_nnftsmc compensator: {checkpoint or "none (a = 0)"}')
    results = {'law': ns.law, 'repeat': ns.repeat, 'cpus': os.cpu_count(),
               'checkpoint': checkpoint if ns.law == 'ddpg_nnftsmc' else None,
               'load_average_before': os.getloadavg()}
    latencies = {'lockstep': {}, 'realtime': {}, 'floor': {}}
    with tempfile.TemporaryDirectory(prefix='nnftsmc_ros_bench_') as folder:
        if ns.only in (None, 'lockstep') and _select(LOCKSTEP_VARIANTS, ns.variants):
            path = scenario_with_duration(ns.duration, folder, ns.scenario)
            short = scenario_with_duration(1.0, folder, ns.scenario) if ns.cpu else None
            print(f'lockstep, {ns.law}, {ns.duration:g} s at dt 1 ms, median of {ns.repeat}:')
            results['lockstep'] = bench_lockstep(path, ns.law, ns.repeat,
                                                 _select(LOCKSTEP_VARIANTS, ns.variants),
                                                 latencies=latencies['lockstep'],
                                                 checkpoint=checkpoint, short_path=short)
        if ns.only in (None, 'realtime') and _select(REALTIME_VARIANTS, ns.variants):
            path = scenario_with_duration(ns.realtime_duration, folder, ns.scenario)
            print(f'realtime 1 kHz, {ns.law}, {ns.realtime_duration:g} s, median of '
                  f'{ns.repeat}:')
            results['realtime'] = bench_realtime(path, ns.law, ns.repeat,
                                                 _select(REALTIME_VARIANTS, ns.variants),
                                                 latencies=latencies['realtime'],
                                                 checkpoint=checkpoint)
    if ns.floor:
        print(f'floor: bare 1 kHz sleep loop, {ns.realtime_duration:g} s, median of '
              f'{ns.repeat}:')
        results['floor'] = bench_floor(ns.realtime_duration, ns.repeat,
                                       latencies=latencies['floor'])
    results['load_average_after'] = os.getloadavg()
    print(f'load average before {results["load_average_before"][0]:.2f}, after '
          f'{results["load_average_after"][0]:.2f}')
    if ns.report:
        for path in write_report(ns.report, results, latencies):
            print(f'wrote {path}')
    if ns.json:
        write_json(ns.json, results, indent=2)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
