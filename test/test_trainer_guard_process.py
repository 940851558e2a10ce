"""
The trainer node on Panda keeps answering while its guard's rollouts run (issue 22).

A trainer process learning Panda (``scenario_file``) with the bc guard and its own rows
(``guard_own_rows``, recorded from the start actors in the guard's worker process,
``guard_async``): while the worker rolls out, the node takes transition batches (counted in
``~/status``), publishes ``/diagnostics``, holds training before its first check (19 updates,
the check after the 20th needs the own rows), and a SIGINT stops it at once, its worker
process with it.

Run as a script it measures how long the trainer's executor is blocked at a Panda guard
check: the largest gap between two ``/diagnostics`` messages (0.2 s period) from the first
batch until the first guard verdict, with ``guard_async`` true (the worker) and false (the
rollouts in the executor's thread, as before the worker)::

    ROS_DOMAIN_ID=81 python test/test_trainer_guard_process.py
"""

import json
import os
import signal
import sys
import time

from nnftsmc_ros.harness.procs import stop_popens
from nnftsmc_ros.learning.arm_design import arm_design
from nnftsmc_ros.learning.compensator import ActorWeights, save_checkpoint
from nnftsmc_ros.learning.live import pack_transitions
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from test_live_n_joints import recorded_rows  # noqa: E402, I100
from test_parameter_guard import start  # noqa: E402

pytestmark = pytest.mark.processes

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
PANDA = os.path.join(ROOT, 'config', 'scenarios', 'panda_default.yaml')


class Feeder:
    """A node of the test's context: sends unsigned Panda batches, records status and diags."""

    def __init__(self, ros, rows):
        """Publish on /ddpg/transitions; subscribe to /trainer/status and /diagnostics."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray, String
        self.node = ros.add(Node('h10ros_feeder', context=ros.context))
        self.rows, self.seq = rows, 0
        self.pub = self.node.create_publisher(
            Float64MultiArray, '/ddpg/transitions',
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.status, self.diagnostics = [], []
        self.node.create_subscription(
            String, '/trainer/status',
            lambda m: self.status.append((time.monotonic(), json.loads(m.data))), 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)

    def _on_diag(self, msg):
        for st in msg.status:
            if 'online DDPG trainer' in st.name:
                values = {kv.key: kv.value for kv in st.values}
                self.diagnostics.append((time.monotonic(), values))

    def send(self, rows=100):
        """Publish the next ``rows`` rows as one batch of source 'feeder'."""
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension
        a = (self.seq * rows) % max(1, self.rows.shape[0] - rows)
        data, dims = pack_transitions(self.rows[a:a + rows], 'feeder', self.seq, 's')
        msg = Float64MultiArray()
        msg.data = [float(v) for v in data]
        msg.layout.dim = [MultiArrayDimension(label=x, size=int(y), stride=int(z))
                          for x, y, z in dims]
        self.pub.publish(msg)
        self.seq += 1

    def last(self):
        """Return the last status (empty before one came)."""
        return self.status[-1][1] if self.status else {}


def start_trainer(tmp_path, guard_async=True, draws=8, window=2.0):
    """Start a Panda trainer (untrained start actors); return (Popen, log path, rows)."""
    design = arm_design(7, 'panda')
    actors = ActorWeights.random(design, seed=3)
    checkpoint = str(tmp_path / 'start_panda.npz')
    save_checkpoint(checkpoint, actors, {})
    log = str(tmp_path / 'trainer.log')
    proc = start('trainer', '-p', f'scenario_file:={PANDA}', '-p', f'checkpoint_in:={checkpoint}',
                 '-p', "weights_key_file:=''", '-p', 'transitions_allow_unsigned:=true',
                 '-p', 'min_buffer:=300', '-p', 'batch_size:=64', '-p', 'publish_every:=20',
                 '-p', 'warm_updates:=1000', '-p', 'guard:=bc', '-p', 'guard_own_rows:=true',
                 '-p', f'guard_async:={str(guard_async).lower()}',
                 '-p', f'guard_draws:={draws}', '-p', f'guard_window:={window}',
                 '-p', 'diagnostics_period:=0.2', log=log)
    return proc, log, recorded_rows(7, actors, 0.6)


def _children(pid):
    """Return the pids of the children of ``pid`` (Linux /proc)."""
    out = set()
    for task in os.listdir(f'/proc/{pid}/task'):
        try:
            with open(f'/proc/{pid}/task/{task}/children', encoding='ascii') as f:
                out.update(int(p) for p in f.read().split())
        except OSError:
            pass
    return out


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as f:
            return f.read().split(') ')[1][0] != 'Z'
    except OSError:
        return False


def test_panda_trainer_answers_while_its_guard_rolls_out_and_stops(ros, tmp_path):
    # A long own-rows job (16 rollouts of 4 s of Panda): the node is stopped under it.
    proc, log, rows = start_trainer(tmp_path, draws=16, window=4.0)
    feeder = Feeder(ros, rows)
    try:
        assert ros.spin_until(lambda: feeder.status, timeout=120.0), open(log).read()
        assert feeder.last()['guard_job'] == 'own_rows'  # from the start
        for _ in range(5):
            feeder.send()
            ros.spin_for(0.05)
        assert ros.spin_until(lambda: feeder.last().get('updates') == 19, timeout=120.0), \
            (feeder.last(), open(log).read())
        held = len(feeder.status)
        taken = feeder.last()['transitions']
        diags = len(feeder.diagnostics)
        for _ in range(5):  # while the worker rolls out: batches taken, diagnostics sent
            feeder.send()
            ros.spin_for(0.2)
        assert ros.spin_until(lambda: feeder.last()['transitions'] > taken, timeout=60.0)
        assert ros.spin_until(lambda: len(feeder.diagnostics) >= diags + 3, timeout=60.0)
        pending = [s for _, s in feeder.status[held:]]
        assert pending and all(s['guard_job'] == 'own_rows' and s['updates'] == 19
                               for s in pending), pending[-1]
        assert feeder.diagnostics[-1][1]['guard_job'] == 'own_rows'
        workers = _children(proc.pid)
        assert workers, 'no worker process'
        proc.send_signal(signal.SIGINT)
        assert ros.spin_until(lambda: proc.poll() is not None, timeout=60.0), open(log).read()
    finally:
        stop_popens([proc], grace=5.0)
    text = open(log, encoding='utf-8', errors='replace').read()
    assert proc.returncode == 0, text[-3000:]
    assert 'Traceback' not in text and 'stops with its own_rows job unfinished' in text, text
    assert 'worker process died' not in text, text
    end = time.monotonic() + 30.0
    while any(_alive(p) for p in workers) and time.monotonic() < end:
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers), workers


def measure(guard_async, tmp_path):
    """
    Return /diagnostics gaps (s) of a Panda trainer and the s to its first guard verdict.

    (largest gap, largest gap that began with the worker busy, median gap, s to the verdict)
    """
    from ros_graph_test_utils import Ros
    ros = Ros()
    proc, log, rows = start_trainer(tmp_path, guard_async)
    feeder = Feeder(ros, rows)
    try:
        assert ros.spin_until(lambda: feeder.status, timeout=120.0), open(log).read()
        begin = time.monotonic()
        while not feeder.last().get('guard_last') and time.monotonic() - begin < 600.0:
            feeder.send()
            ros.spin_for(0.1)
        verdict = time.monotonic() - begin
        ros.spin_for(2.0)
    finally:
        stop_popens([proc], grace=5.0)
        ros.close()
    diags = [(t, v) for t, v in feeder.diagnostics if t >= begin]
    gaps = [(b[0] - a[0], a[1].get('guard_job', '')) for a, b in zip(diags, diags[1:])]
    in_flight = [g for g, job in gaps if job]
    return (max(g for g, _ in gaps), max(in_flight, default=float('nan')),
            sorted(g for g, _ in gaps)[len(gaps) // 2], verdict)


if __name__ == '__main__':
    import tempfile
    import pathlib
    for mode in (False, True):
        with tempfile.TemporaryDirectory() as tmp:
            gap, in_flight, median, verdict = measure(mode, pathlib.Path(tmp))
        load = os.getloadavg()
        print(f'guard_async {mode}: /diagnostics gaps (period 0.2 s): largest {gap:.2f} s, '
              f'largest with the worker busy {in_flight:.2f} s, median {median:.2f} s; '
              f'first verdict {verdict:.1f} s after the first batch; load average '
              f'{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}', flush=True)
