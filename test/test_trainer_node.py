"""In-process tests of the trainer node (private rclpy Context): weights out, transitions in."""

import json

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, default_checkpoint_path,
                                              load_checkpoint)
from nnftsmc_ros.learning.live import pack_transitions, TransitionRecorder
from nnftsmc_ros.names import TRANSITIONS_TOPIC, WEIGHTS_TOPIC
from nnftsmc_ros.nodes.trainer import Trainer
from nnftsmc_ros.ros.messages import msg_to_flat
from nnftsmc_ros.ros.qos import latched_qos
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

pytestmark = pytest.mark.ros


class Peer(Node):
    """The controller's side of the live loop: sends transitions, receives weights."""

    def __init__(self, context):
        """Subscribe to the weights (latched) and the trainer status; publish transitions."""
        super().__init__('peer', context=context)
        self.weights, self.status = [], []
        self.create_subscription(Float64MultiArray, WEIGHTS_TOPIC, self._on_weights,
                                 latched_qos())
        self.create_subscription(String, '/trainer/status',
                                 lambda m: self.status.append(json.loads(m.data)), 10)
        self.pub = self.create_publisher(
            Float64MultiArray, TRANSITIONS_TOPIC,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def _on_weights(self, msg):
        data, dims = msg_to_flat(msg)
        self.weights.append(ActorWeights.from_flat(data, dims))

    def send(self, rows):
        """Publish a batch of transition rows."""
        data, dims = pack_transitions(rows)
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
        msg.data = data.tolist()
        self.pub.publish(msg)


def make_trainer(ros, **params):
    """Create a trainer with parameter overrides."""
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(Trainer(context=ros.context, parameter_overrides=overrides))


def test_late_subscriber_gets_latched_versioned_weights(ros, tmp_path):
    """A controller started after the trainer receives the checkpoint's weights and version."""
    path = default_checkpoint_path()
    shipped, _ = load_checkpoint(path)
    out = tmp_path / 'out.npz'
    make_trainer(ros, checkpoint_in=path, checkpoint_out=str(out))
    ros.spin_for(0.2)
    peer = ros.add(Peer(ros.context))
    assert ros.spin_until(lambda: peer.weights, timeout=5.0)
    got = peer.weights[-1]
    assert got.version == shipped.version
    assert np.allclose(got.to_flat()[0], shipped.to_flat()[0], atol=1e-6)
    assert load_checkpoint(str(out))[0].version == shipped.version


def test_bad_transition_messages_are_rejected(ros):
    """Wrong layouts are counted and refused; non-finite rows dropped; the node carries on."""
    trainer = make_trainer(ros, min_buffer=10000)
    peer = ros.add(Peer(ros.context))
    bad = Float64MultiArray()
    bad.layout.dim = [MultiArrayDimension(label='transition', size=2, stride=40)]
    bad.data = [0.0] * 40
    peer.pub.publish(bad)
    rows = np.zeros((3, 24))
    rows[1, 5] = np.nan
    peer.send(rows)
    assert ros.spin_until(lambda: trainer.rejected == 1 and trainer.accepted == 1)
    assert trainer.dropped_rows == 1
    assert len(trainer.buffers[0]) + len(trainer.holdout[0]) == 2  # 1 in 10 held out
    assert ros.spin_until(lambda: peer.status and peer.status[-1]['rejected'] == 1)


def _episode(weights, steps, sigma=0.0, seed=0):
    sc = load_scenario()
    comp = Compensator(weights)
    comp.set_exploration(sigma, seed)
    rec = TransitionRecorder(comp)
    law = build_law(sc, 'ddpg_nnftsmc', compensator=rec)
    ep = run_episode(sc, law, steps=steps)
    return rec.drain(), ep.metrics()


def test_online_learning_through_the_trainer_beats_untrained(ros):
    """Episodes -> transitions -> trainer -> weights: the error falls against the untrained."""
    trainer = make_trainer(ros, min_buffer=500, warm_updates=1000, updates_per_timer=25,
                           timer_period=0.01, publish_every=100, seed=0)
    peer = ros.add(Peer(ros.context))
    assert ros.spin_until(lambda: peer.weights)
    untrained = peer.weights[-1]
    _, before = _episode(untrained, 2000)
    for round_ in range(4):
        rows, _ = _episode(peer.weights[-1], 2000, sigma=0.05, seed=round_)
        for k in range(0, len(rows), 500):
            peer.send(rows[k:k + 500])
        target = trainer.updates + 250
        assert ros.spin_until(lambda: trainer.updates >= target, timeout=30.0)
        ros.spin_until(lambda: peer.weights[-1].version >= trainer.version - 100)
    assert peer.weights[-1].version > untrained.version
    _, after = _episode(peer.weights[-1], 2000)
    print('online learning, 2 s of the default scenario: untrained', before['rms_position'],
          '-> trained', after['rms_position'], 'version', peer.weights[-1].version)
    assert max(after['rms_position']) < 0.5 * max(before['rms_position'])


def test_live_loop_swaps_weights_and_survives_the_trainer(ros):
    """A controller-side LiveLink takes new actors mid-run and outlives the trainer."""
    from nnftsmc_ros.learning.compensator import CompensatorDesign
    from nnftsmc_ros.control.simulate import build_plant
    from nnftsmc_ros.ros.live_link import LiveLink
    sc = load_scenario()
    comp = Compensator(ActorWeights.random(CompensatorDesign(), seed=0))
    host = ros.add(Node('controller_host', context=ros.context))
    link = LiveLink(host, comp, send_every=250, exploration_sigma=0.05, seed=0)
    trainer = make_trainer(ros, min_buffer=500, warm_updates=2000, updates_per_timer=25,
                           timer_period=0.01, publish_every=100)
    law = build_law(sc, 'ddpg_nnftsmc', compensator=link.law_compensator)
    plant = build_plant(sc)
    law.reset()
    versions, errors, kill_at = [], [], 5000
    for k in range(8000):
        t = k * sc.dt
        qd, dqd, ddqd = sc.reference.sample(t)
        x = plant.x
        tau = law.compute(t, (x[0], x[1]), (x[2], x[3]), qd, dqd, ddqd)
        plant.step(*tau)
        link.after_tick()
        errors.append((x[0] - qd[0], x[1] - qd[1]))
        versions.append(link.version)
        if k % 50 == 0:
            ros.spin_for(0.01)
        if k == kill_at:
            ros.executor.remove_node(trainer)
            ros.nodes.remove(trainer)
            trainer.destroy_node()
    errors = np.abs(np.array(errors))
    print('live loop: accepted', link.accepted, 'sent', link.sent, 'version at kill',
          versions[kill_at], 'max |e1| first 1 s', errors[:1000].max(axis=0),
          'last 1 s', errors[-1000:].max(axis=0))
    assert link.accepted > 1 and link.sent > 10
    assert versions[kill_at] > versions[0]
    assert len(set(versions[kill_at + 200:])) == 1  # nothing arrives after the trainer died
    assert np.all(np.isfinite(errors))
    assert errors[-1000:].max() < 0.05  # still controlling, with the last good actor
