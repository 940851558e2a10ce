"""
Fault campaign: SIGINT and SIGKILL of the graph's nodes at random moments, repeated.

``python -m nnftsmc_ros.harness.fault_campaign --rounds 20 --seed 0 --output runs/faults``
starts arm_sim (real time, a long scenario), the controller and a recorder, and a monitor in
this process that checks every ``/joint_states`` and ``/effort_controller/commands`` message
for non-finite values.  Each round picks a node and a signal at random (seeded), waits a
random 0.5-2.5 s, signals it, checks how it ended, and starts it again (a new recorder bag
each time).  At the end it counts:

- processes that died: a node that exited without being signalled, or that answered SIGINT
  with anything but a clean exit (code 0, no traceback);
- non-finite values on the topics;
- recorder data lost beyond the last flush: a SIGKILLed recorder's bag must hold its
  messages up to at most ``FLUSH_WINDOW`` s before the kill, a SIGINTed one a complete bag.

The counters are printed as a table and written to ``<output>/faults.json``.  Exit code 1
when any counter is non-zero.
"""

import argparse
import math
import os
import random
import signal
import sys
import time

from nnftsmc_ros.arm.scenario import default_scenario_path
from nnftsmc_ros.harness.launch import isolate_this_process, ros_args, start_node
from nnftsmc_ros.harness.procs import ProcessGroup
from nnftsmc_ros.reporting.report import write_json
import yaml

#: s: a SIGKILLed recorder may lose at most this much (its flush period is 0.5 s).
FLUSH_WINDOW = 1.0
VICTIMS = ('controller', 'recorder', 'arm_sim')
SIGNALS = (signal.SIGINT, signal.SIGKILL)


class Monitor:
    """Count messages and non-finite values on the loop topics (in this process)."""

    def __init__(self):
        """Create the node on a private context and spin it in a thread."""
        from nnftsmc_ros.names import COMMANDS_TOPIC, JOINT_STATES_TOPIC
        from nnftsmc_ros.ros.qos import stream_qos
        from nnftsmc_ros.harness.monitor import NodeThread
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        self._spinner = NodeThread('fault_monitor')
        self.context, self.node = self._spinner.context, self._spinner.node
        self.counts = {'states': 0, 'commands': 0, 'nonfinite': 0}
        self.node.create_subscription(JointState, JOINT_STATES_TOPIC, self._state, stream_qos(100))
        self.node.create_subscription(Float64MultiArray, COMMANDS_TOPIC, self._command,
                                      stream_qos(100))
        self._spinner.start()

    def _check(self, values):
        if not all(math.isfinite(v) for v in values):
            self.counts['nonfinite'] += 1

    def _state(self, msg):
        self.counts['states'] += 1
        self._check(list(msg.position) + list(msg.velocity) + list(msg.effort))

    def _command(self, msg):
        self.counts['commands'] += 1
        self._check(msg.data)

    def close(self):
        """Stop spinning and shut the context down."""
        self._spinner.close(timeout=5.0)


def _write_scenario(out_dir, seconds):
    with open(default_scenario_path(), encoding='utf-8') as handle:
        data = yaml.safe_load(handle)
    data['duration'] = float(seconds)
    data['name'] = 'fault_campaign'
    path = os.path.join(out_dir, 'scenario.yaml')
    with open(path, 'w', encoding='utf-8') as handle:
        yaml.safe_dump(data, handle)
    return path


def _bag_check(path, killed_at, how, log_lines=()):
    """
    Return the data lost beyond the last flush in the bag at ``path`` (0 or 1).

    A recorder stopped before it subscribed to any topic (its log has no ``recording /...``
    line: still importing, or stopped before it started) accepted nothing, so nothing of it
    can be lost, bag or no bag.
    """
    from nnftsmc_ros.bags import BagError, BagReader
    if not any(' recording /' in line for line in log_lines):
        return 0
    try:
        reader = BagReader(path)
        last = None
        for message in reader.messages():
            last = message.log_time if last is None else max(last, message.log_time)
    except BagError:
        return 1
    if last is None:
        return 1
    if how == signal.SIGINT:
        return 0 if reader.metadata is not None and reader.report.ok else 1
    return 0 if last / 1e9 >= killed_at - FLUSH_WINDOW else 1


def _start(group, node, index, scenario, out_dir):
    name = f'{node}_{index}'
    if node == 'arm_sim':
        args = ros_args(params=[('scenario_file', scenario), ('mode', 'realtime'),
                                ('wait_for_controller', False)])
    elif node == 'controller':
        args = ros_args(params=[('scenario_file', scenario), ('control_law', 'nnftsmc')])
    else:
        args = ros_args(params=[('output', os.path.join(out_dir, f'bag_{index}')),
                                ('discovery_period', 0.2)])
    return start_node(group, name, node, args)


def run_campaign(out_dir, rounds=6, seed=0, output=None):
    """Run the campaign; return the counters (see the module docstring)."""
    os.makedirs(out_dir, exist_ok=True)
    rng = random.Random(seed)
    scenario = _write_scenario(out_dir, 3600.0)
    isolate_this_process()  # the monitor talks to the nodes it starts, nobody else
    monitor = Monitor()
    group = ProcessGroup(output=output, log_dir=os.path.join(out_dir, 'logs'))
    result = {'rounds': rounds, 'seed': seed, 'faults': {}, 'died': 0, 'nonfinite': 0,
              'data_lost': 0, 'events': []}
    try:
        current = {n: _start(group, n, 0, scenario, out_dir) for n in VICTIMS}
        time.sleep(3.0)
        for index in range(1, rounds + 1):
            for name, child in current.items():
                if not child.running():  # died on its own since the last round
                    result['died'] += 1
                    result['events'].append(f'{child.name} exited unsignalled: '
                                            f'{child.returncode}')
                    current[name] = _start(group, name, index, scenario, out_dir)
            victim = rng.choice(VICTIMS)
            sig = rng.choice(SIGNALS)
            time.sleep(rng.uniform(0.5, 2.5))
            child = current[victim]
            child.stop_requested = True
            killed_at = time.time()
            child.signal(sig)
            try:
                child.popen.wait(timeout=15.0)
            except Exception:  # noqa: B902 - TimeoutExpired: a hang counts as a death
                child.signal(signal.SIGKILL)
                child.popen.wait(timeout=5.0)
                result['died'] += 1
            key = f'{victim} {signal.Signals(sig).name}'
            result['faults'][key] = result['faults'].get(key, 0) + 1
            clean = child.returncode == (0 if sig == signal.SIGINT else -signal.SIGKILL)
            if child.reader is not None:
                child.reader.join(timeout=2.0)
            if sig == signal.SIGINT and any('Traceback' in line for line in child.tail):
                clean = False
            if not clean:
                result['died'] += 1
                result['events'].append(f'{child.name} after {key}: {child.returncode}')
            if victim == 'recorder':
                lost = _bag_check(os.path.join(out_dir, f'bag_{child.name.split("_")[-1]}'),
                                  killed_at, sig, list(child.tail))
                result['data_lost'] += lost
                if lost:
                    result['events'].append(f'{child.name}: data lost beyond the last flush')
            current[victim] = _start(group, victim, index, scenario, out_dir)
            time.sleep(1.0)
        time.sleep(1.0)
    finally:
        codes = group.stop_all(sigint_timeout=10.0)
        monitor.close()
    result['nonfinite'] = monitor.counts['nonfinite']
    result['states_seen'] = monitor.counts['states']
    result['commands_seen'] = monitor.counts['commands']
    result['final_exit_codes'] = {k: v for k, v in codes.items() if v not in (0, -9)}
    write_json(os.path.join(out_dir, 'faults.json'), result, indent=2)
    return result


def main(argv=None):
    """Run the campaign from the command line; return 1 when anything failed."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='fault_campaign', formatter_class=HelpFormatter,
                                     description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--rounds', type=int, default=20, help='faults to inject')
    parser.add_argument('--seed', type=int, default=0, help='random choices')
    parser.add_argument('--output', default='runs/faults', help='run directory')
    args = parser.parse_args(argv)
    result = run_campaign(args.output, args.rounds, args.seed)
    print(f'faults injected: {sum(result["faults"].values())} '
          f'({", ".join(f"{k}: {v}" for k, v in sorted(result["faults"].items()))})')
    print(f'processes that died: {result["died"]}; non-finite outputs: {result["nonfinite"]} '
          f'(of {result["states_seen"]} states, {result["commands_seen"]} commands); '
          f'data lost beyond the last flush: {result["data_lost"]}')
    for event in result['events']:
        print(f'  {event}')
    return 1 if result['died'] or result['nonfinite'] or result['data_lost'] else 0


if __name__ == '__main__':
    sys.exit(main())
