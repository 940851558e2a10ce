"""The trainer as its own process: latched weights reach a controller; killing it is harmless."""

import os
import signal
import subprocess
import sys
import time

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, build_plant
from nnftsmc_ros.harness.launch import ros_environment
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, CompensatorDesign,
                                              default_checkpoint_path, load_checkpoint)
from nnftsmc_ros.ros.live_link import LiveLink
import numpy as np
import pytest
from rclpy.node import Node
import yaml

pytestmark = pytest.mark.processes

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def start_trainer(tmp_path, **params):
    """Start ``python -m nnftsmc_ros.nodes.trainer`` with a params file; return the Popen."""
    path = tmp_path / 'trainer.yaml'
    path.write_text(yaml.safe_dump({'trainer': {'ros__parameters': params}}))
    log = open(tmp_path / 'trainer.log', 'wb')
    try:
        return subprocess.Popen(
            [sys.executable, '-m', 'nnftsmc_ros.nodes.trainer', '--ros-args', '--params-file',
             str(path)], stdout=log, stderr=subprocess.STDOUT,
            env=ros_environment({'PYTHONPATH': ROOT}), start_new_session=True)
    finally:
        log.close()


def test_trainer_process_weights_then_sigkill(ros, tmp_path):
    """Weights from the trainer process reach the controller; SIGKILL leaves it controlling."""
    shipped, _ = load_checkpoint(default_checkpoint_path())
    out = tmp_path / 'out.npz'
    proc = start_trainer(tmp_path, checkpoint_in=default_checkpoint_path(),
                         checkpoint_out=str(out), min_buffer=500, publish_every=50)
    try:
        sc = load_scenario()
        comp = Compensator(ActorWeights.random(CompensatorDesign(), seed=0))
        host = ros.add(Node('controller_host', context=ros.context))
        link = LiveLink(host, comp, send_every=200)
        assert ros.spin_until(lambda: link.version >= shipped.version, timeout=30.0), (
            (tmp_path / 'trainer.log').read_text())
        law = build_law(sc, 'ddpg_nnftsmc', compensator=link.law_compensator)
        plant = build_plant(sc)
        law.reset()
        errors = []
        for k in range(3000):
            t = k * sc.dt
            qd, dqd, ddqd = sc.reference.sample(t)
            x = plant.x
            plant.step(*law.compute(t, (x[0], x[1]), (x[2], x[3]), qd, dqd, ddqd))
            link.after_tick()
            errors.append((x[0] - qd[0], x[1] - qd[1]))
            if k % 100 == 0:
                ros.spin_for(0.01)
            if k == 1500:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        errors = np.abs(np.array(errors))
        assert proc.returncode == -signal.SIGKILL
        assert link.sent >= 10 and link.rejected == 0
        assert np.all(np.isfinite(errors)) and errors[-1000:].max() < 0.01
        assert load_checkpoint(str(out))[0].version >= shipped.version
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_trainer_process_sigint_saves_and_exits(tmp_path):
    """SIGINT ends the trainer cleanly (exit code 0) after saving its checkpoint."""
    out = tmp_path / 'final.npz'
    proc = start_trainer(tmp_path, checkpoint_out=str(out))
    try:
        deadline = time.monotonic() + 30.0
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert out.exists(), (tmp_path / 'trainer.log').read_text()
        out.unlink()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
        assert load_checkpoint(str(out))[0].version == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_trainer_process_survives_1e300_transitions_and_trains_on(ros, tmp_path):
    """One message of finite 1e300 values (once: NaN loss, exit 1): dropped; training goes on."""
    from nnftsmc_ros.control.simulate import run_episode
    from nnftsmc_ros.learning.live import pack_transitions, TransitionRecorder
    from nnftsmc_ros.learning.weights_auth import generate_key, load_key, verify
    from nnftsmc_ros.names import TRANSITIONS_TOPIC, WEIGHTS_TOPIC
    from nnftsmc_ros.ros.messages import msg_to_flat
    from nnftsmc_ros.ros.qos import latched_qos
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
    import json
    key_file = generate_key(str(tmp_path / 'weights.key'))
    key = load_key(key_file)
    proc = start_trainer(tmp_path, min_buffer=300, batch_size=64, warm_updates=60,
                         publish_every=20, weights_key_file=key_file, timer_period=0.02)
    try:
        host = ros.add(Node('peer', context=ros.context))
        got, status = [], []

        def on_weights(msg):
            data, dims = msg_to_flat(msg)
            dims, _, _, _ = verify(key, data, dims)
            got.append(ActorWeights.from_flat(data, dims))
        host.create_subscription(Float64MultiArray, WEIGHTS_TOPIC, on_weights, latched_qos())
        host.create_subscription(String, '/trainer/status',
                                 lambda m: status.append(json.loads(m.data)), 10)
        pub = host.create_publisher(Float64MultiArray, TRANSITIONS_TOPIC,
                                    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        assert ros.spin_until(lambda: got and pub.get_subscription_count(), timeout=60.0), (
            (tmp_path / 'trainer.log').read_text())

        seq = []

        def send(rows):  # signed: a trainer with a key takes nothing else
            seq.append(len(seq))
            data, dims = pack_transitions(rows, 'peer', seq[-1], 's', key=key)
            msg = Float64MultiArray()
            msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c)
                              for a, b, c in dims]
            msg.data = data.tolist()
            pub.publish(msg)
        send(np.full((100, 24), 1e300))
        comp = Compensator(ActorWeights.random(CompensatorDesign(), seed=0))
        comp.set_exploration(0.05, 0)
        rec = TransitionRecorder(comp)
        sc = load_scenario()
        run_episode(sc, build_law(sc, 'ddpg_nnftsmc', compensator=rec), steps=1000)
        rows = rec.drain()
        for k in range(0, len(rows), 250):
            send(rows[k:k + 250])
        assert ros.spin_until(lambda: status and status[-1]['updates'] >= 100, timeout=60.0), (
            status[-1:], (tmp_path / 'trainer.log').read_text()[-2000:])
        assert proc.poll() is None
        last = status[-1]
        assert last['out_of_bounds_rows'] == 100 and last['training_errors'] == 0
        assert last['nonfinite_losses'] == 0 and last['loss'] is not None
        assert ros.spin_until(lambda: got[-1].version > 0, timeout=30.0)
        assert all(np.all(np.isfinite(w.to_flat()[0])) for w in got)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
