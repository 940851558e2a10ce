"""
Benchmark the recorder: publish at 1 kHz for N s, record in a separate process, compare.

Run ``python -m nnftsmc_ros.tools.bag_benchmark [--seconds 60] [--rate 1000]
[--streams 3]`` (``--player``: benchmark the player instead). The publisher runs in this
process; the recorder is started as its own process (``python -m
nnftsmc_ros.nodes.recorder``), as ``ros2 run`` would. Reported:
messages published and found in the bag per topic, the achieved publish rate (Hz), the
recorder's CPU time (s, user + system, from /proc while recording and from the rusage of
the whole process) and its CPU share of one core, and the bag size (bytes).

By default the three loop topics of the stack are published (``/joint_states``,
``/effort_controller/commands``, ``/reference``, each at ``--rate``); ``--streams 1`` only
publishes ``/joint_states``. ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE are taken from the
environment (LOCALHOST and a domain derived from the pid when unset).
"""

import argparse
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from nnftsmc_ros.harness.launch import node_command, ros_args, ros_environment
from nnftsmc_ros.names import (COMMANDS_TOPIC, JOINT_NAMES, JOINT_STATES_TOPIC, PLAYER_NODE,
                               RECORDER_NODE, REFERENCE_TOPIC)


def sleep_until(target):
    """
    Wait until ``time.perf_counter()`` reaches ``target`` (s): sleep, then spin the last ms.

    The publishers of the benchmark and of the tests keep an absolute 1 kHz schedule with it.
    """
    while True:
        remaining = target - time.perf_counter()
        if remaining <= 0:
            return
        if remaining > 0.0015:
            time.sleep(remaining - 0.001)


def _proc_cpu_seconds(pid: int) -> float:
    """Return user + system CPU seconds of a live process from /proc/<pid>/stat."""
    with open(f'/proc/{pid}/stat', encoding='ascii') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    ticks = os.sysconf('SC_CLK_TCK')
    return (int(fields[11]) + int(fields[12])) / ticks


def _children_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _percentile(values, q):
    if not values:
        return float('nan')
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q / 100.0 * len(ordered)))]


def run(seconds: float = 60.0, rate: float = 1000.0, streams: int = 3,
        output: str = '', keep: bool = False, depth: int = 1000,
        publisher_depth: int = 1000) -> dict:
    """
    Run one benchmark and return its numbers as a dict.

    ``seconds``: publishing time (s); ``rate``: Hz per topic; ``streams``: 1 or 3 topics;
    ``output``: bag directory (default: a temporary one, removed unless ``keep``);
    ``depth``: the recorder's subscription queue depth (messages);
    ``publisher_depth``: the publishers' history depth (messages, RELIABLE, KEEP_LAST).
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ..bags import BagReader

    workdir = None
    if not output:
        workdir = tempfile.mkdtemp(prefix='bag_benchmark_')
        output = os.path.join(workdir, 'bench')
    topics = [(JOINT_STATES_TOPIC, JointState), (COMMANDS_TOPIC, Float64MultiArray),
              (REFERENCE_TOPIC, JointState)][:max(1, min(3, streams))]
    recorder = node_command(RECORDER_NODE)
    env = ros_environment(recorder.env)
    log_path = output.rstrip('/') + '.recorder.log'
    cmd = recorder.argv + ros_args(params=[('output', output), ('qos_depth', depth),
                                           ('topics', [name for name, _ in topics])])
    cpu_children_before = _children_cpu_seconds()
    log = open(log_path, 'wb')
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bag_benchmark_publisher', context=context)
    result = {}
    try:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, publisher_depth),
                         reliability=ReliabilityPolicy.RELIABLE)
        publishers = [node.create_publisher(cls, name, qos) for name, cls in topics]
        deadline = time.monotonic() + 30.0
        while any(p.get_subscription_count() < 1 for p in publishers):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError('the recorder did not subscribe; see ' + log_path)
            time.sleep(0.05)
        time.sleep(0.2)
        n = int(seconds * rate)
        state = JointState(name=list(JOINT_NAMES), position=[0.0, 0.0],
                           velocity=[0.0, 0.0], effort=[0.0, 0.0])
        command = Float64MultiArray(data=[0.0, 0.0])
        period = 1.0 / rate
        lateness = []
        published = {name: 0 for name, _ in topics}
        cpu_start = _proc_cpu_seconds(proc.pid)
        start = time.perf_counter()
        for k in range(n):
            target = start + k * period
            sleep_until(target)
            lateness.append(time.perf_counter() - target)
            t = k * period
            state.header.stamp.sec = int(t)
            state.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 10**9
            state.position[0] = float(k)
            command.data[0] = float(k)
            for (name, _), pub in zip(topics, publishers):
                pub.publish(serialize_message(command if name.endswith('commands')
                                              else state))
                published[name] += 1
        elapsed = time.perf_counter() - start
        time.sleep(1.5)  # the recorder drains its queue and flushes (<= 0.5 s)
        cpu_end = _proc_cpu_seconds(proc.pid)
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        cpu_total = _children_cpu_seconds() - cpu_children_before
        reader = BagReader(output)
        recorded = {name: 0 for name, _ in topics}
        for message in reader.messages():
            if message.topic in recorded:
                recorded[message.topic] += 1
        size = sum(os.path.getsize(f) for f in reader.files)
        result = {
            'seconds': seconds, 'rate_hz_per_topic': rate, 'topics': len(topics),
            'recorder_depth': depth, 'publisher_depth': publisher_depth,
            'published': published, 'recorded': recorded,
            'lost': {k: published[k] - recorded[k] for k in published},
            'publish_rate_hz': round((n - 1) / elapsed, 1) if elapsed > 0 else None,
            'publish_lateness_ms_p50_p99_max': [
                round(1e3 * _percentile(lateness, 50), 3),
                round(1e3 * _percentile(lateness, 99), 3), round(1e3 * max(lateness), 3)],
            'recorder_cpu_s_while_recording': round(cpu_end - cpu_start, 2),
            'recorder_cpu_share_of_one_core': round((cpu_end - cpu_start) / (elapsed + 1.5), 3),
            'recorder_cpu_s_total_incl_startup_and_close': round(cpu_total, 2),
            'recorder_exit_code': code, 'bag_bytes': size,
            'bag_complete': reader.report.ok, 'bag': output if keep or not workdir else None,
        }
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        if workdir and not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    return result


def run_player(seconds: float = 10.0, rate: float = 1000.0, streams: int = 3) -> dict:
    """
    Write a bag of ``seconds`` at ``rate`` Hz per topic, play it with a player process.

    Returns the messages in the bag and received, the span (s) between the first and the
    last reception against the bag's span, and the spacing of receptions on one topic.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from ..bags import BagWriter

    workdir = tempfile.mkdtemp(prefix='bag_benchmark_play_')
    path = os.path.join(workdir, 'play')
    names = [JOINT_STATES_TOPIC, REFERENCE_TOPIC, '/extra'][:max(1, min(3, streams))]
    n = int(seconds * rate)
    step = int(round(1e9 / rate))
    t0 = 1_700_000_000 * 10**9
    with BagWriter(path) as writer:
        for name in names:
            writer.add_topic(name, 'sensor_msgs/msg/JointState')
        for k in range(n):
            data = serialize_message(JointState(position=[float(k)]))
            for name in names:
                writer.write(name, data, t0 + k * step)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bag_benchmark_sink', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    arrivals = {name: [] for name in names}
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for name in names:
        node.create_subscription(JointState, name,
                                 lambda data, name=name: arrivals[name].append(
                                     time.monotonic()), qos, raw=True)
    player = node_command(PLAYER_NODE)
    proc = subprocess.Popen(player.argv + ros_args(params=[('bag', path), ('delay', 2.0)]),
                            env=ros_environment(player.env), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + seconds + 60
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        shutil.rmtree(workdir, ignore_errors=True)
    everything = sorted(t for times in arrivals.values() for t in times)
    first = arrivals[names[0]]
    gaps = [1e3 * (b - a) for a, b in zip(first, first[1:])]
    return {
        'seconds': seconds, 'rate_hz_per_topic': rate, 'topics': len(names),
        'in_bag': n * len(names), 'received': len(everything),
        'span_s': round(everything[-1] - everything[0], 4) if everything else None,
        'bag_span_s': (n - 1) * step / 1e9,
        'spacing_ms_p1_p50_p99': [round(_percentile(gaps, q), 3) for q in (1, 50, 99)],
        'player_exit_code': proc.returncode,
    }


def main(argv=None):
    """Parse the arguments, run the benchmark, print the numbers; exit 1 if any was lost."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1],
                                     formatter_class=HelpFormatter)
    parser.add_argument('--seconds', type=float, default=60.0, help='publishing time (s)')
    parser.add_argument('--rate', type=float, default=1000.0, help='rate per topic (Hz)')
    parser.add_argument('--streams', type=int, default=3, choices=(1, 3),
                        help='1: /joint_states only; 3: the three loop topics')
    parser.add_argument('--depth', type=int, default=1000,
                        help='recorder subscription depth (messages)')
    parser.add_argument('--publisher-depth', type=int, default=1000,
                        help='publisher history depth (messages)')
    parser.add_argument('--output', default='', help='bag directory (default: temporary)')
    parser.add_argument('--keep', action='store_true', help='keep the temporary bag')
    parser.add_argument('--player', action='store_true',
                        help='benchmark the player instead: play a bag of that length')
    args = parser.parse_args(argv)
    if args.player:
        result = run_player(args.seconds, args.rate, args.streams)
        print(json.dumps(result, indent=2))
        print(f'played {result["in_bag"]} messages, received {result["received"]}, '
              f'span {result["span_s"]} s for a bag span of {result["bag_span_s"]} s')
        return 0 if result['in_bag'] == result['received'] else 1
    result = run(args.seconds, args.rate, args.streams, args.output, args.keep, args.depth,
                 args.publisher_depth)
    print(json.dumps(result, indent=2))
    total_pub = sum(result['published'].values())
    total_rec = sum(result['recorded'].values())
    print(f'published {total_pub}, recorded {total_rec}, lost {total_pub - total_rec}; '
          f'recorder CPU {result["recorder_cpu_s_while_recording"]} s over '
          f'{args.seconds} s ({100 * result["recorder_cpu_share_of_one_core"]:.1f}% of a core)')
    return 0 if total_pub == total_rec else 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
