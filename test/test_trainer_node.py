"""In-process tests of the trainer node (private rclpy Context): weights out, transitions in."""

import json

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, default_checkpoint_path,
                                              load_checkpoint)
from nnftsmc_ros.learning.live import pack_transitions, TransitionRecorder
from nnftsmc_ros.learning.weights_auth import generate_key, load_key, verify
from nnftsmc_ros.names import TRANSITIONS_TOPIC, WEIGHTS_TOPIC
from nnftsmc_ros.nodes.trainer import Trainer
from nnftsmc_ros.ros.drain import take_pending
from nnftsmc_ros.ros.messages import msg_to_flat
from nnftsmc_ros.ros.qos import latched_qos
import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

pytestmark = pytest.mark.ros


class Peer(Node):
    """The controller's side of the live loop: sends transitions, receives weights."""

    def __init__(self, context, key=None):
        """Subscribe to the weights (latched) and the trainer status; publish transitions."""
        super().__init__('peer', context=context)
        self.key = key
        self.weights, self.status, self.auth = [], [], []
        self.create_subscription(Float64MultiArray, WEIGHTS_TOPIC, self._on_weights,
                                 latched_qos())
        self.create_subscription(String, '/trainer/status',
                                 lambda m: self.status.append(json.loads(m.data)), 10)
        self.pub = self.create_publisher(
            Float64MultiArray, TRANSITIONS_TOPIC,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def _on_weights(self, msg):
        data, dims = msg_to_flat(msg)
        if self.key is not None:
            dims, trainer, epoch, _ = verify(self.key, data, dims)
            self.auth.append((trainer, epoch))
        self.weights.append(ActorWeights.from_flat(data, dims))

    def send(self, rows):
        """Publish a batch of transition rows (signed, with a source, if the peer has a key)."""
        if self.key is None:
            data, dims = pack_transitions(rows)
        else:
            self.seq = getattr(self, 'seq', -1) + 1
            data, dims = pack_transitions(rows, 'peer', self.seq, 's', key=self.key)
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
        msg.data = data.tolist()
        self.pub.publish(msg)


def make_trainer(ros, **params):
    """Create a trainer with parameter overrides (by default an unsigned one)."""
    params.setdefault('weights_key_file', '')
    params.setdefault('transitions_allow_unsigned', not params['weights_key_file'])
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(Trainer(context=ros.context, parameter_overrides=overrides))


def test_late_subscriber_gets_latched_versioned_weights(ros, tmp_path):
    """A controller started after the trainer receives the checkpoint's weights and version."""
    path = default_checkpoint_path()
    shipped, _ = load_checkpoint(path)
    out = tmp_path / 'out.npz'
    key_file = generate_key(str(tmp_path / 'weights.key'))
    trainer = make_trainer(ros, checkpoint_in=path, checkpoint_out=str(out),
                           weights_key_file=key_file, trainer_id='trainer_a')
    ros.spin_for(0.2)
    peer = ros.add(Peer(ros.context, load_key(key_file)))
    assert ros.spin_until(lambda: peer.weights, timeout=5.0)
    got = peer.weights[-1]
    assert got.version == shipped.version
    assert peer.auth[-1] == ('trainer_a', trainer.core.epoch)  # signed: MAC verified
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
    huge = np.full((4, 24), 1e300)  # finite, far out of bounds: once a NaN loss, exit 1
    huge[0] = 0.0
    peer.send(huge)
    c = trainer.core.counters
    assert ros.spin_until(lambda: c['rejected'] == 1 and c['accepted'] == 2)
    assert c['dropped_rows'] == 4 and c['nonfinite_rows'] == 1 and c['out_of_bounds_rows'] == 3
    core = trainer.core
    assert len(core.buffers[0]) + len(core.holdout[0]) == 3  # 1 in 10 held out
    assert ros.spin_until(lambda: peer.status and peer.status[-1]['rejected'] == 1)
    assert peer.status[-1]['loss'] is None  # no update yet: JSON null, not NaN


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
                           timer_period=0.01, publish_every=100, seed=0,
                           guard_own_rows=False)  # 250 updates in 30 s: not the guard's latency
    peer = ros.add(Peer(ros.context))
    assert ros.spin_until(lambda: peer.weights, timeout=60.0)
    untrained = peer.weights[-1]
    _, before = _episode(untrained, 2000)
    for round_ in range(4):
        rows, _ = _episode(peer.weights[-1], 2000, sigma=0.05, seed=round_)
        for k in range(0, len(rows), 500):
            peer.send(rows[k:k + 500])
        target = trainer.core.updates + 250
        # A bound on a hang, not a speed: 250 updates took more than 30 s at load 7.5.
        assert ros.spin_until(lambda: trainer.core.updates >= target, timeout=300.0), (
            trainer.core.updates, target)
        ros.spin_until(lambda: peer.weights[-1].version >= trainer.core.version - 100)
    assert peer.weights[-1].version > untrained.version
    _, after = _episode(peer.weights[-1], 2000)
    print('online learning, 2 s of the default scenario: untrained', before['rms_position'],
          '-> trained', after['rms_position'], 'version', peer.weights[-1].version)
    assert max(after['rms_position']) < 0.5 * max(before['rms_position'])


def test_live_loop_swaps_weights_and_survives_the_trainer(ros, tmp_path):
    """A controller-side LiveLink takes new signed actors mid-run and outlives the trainer."""
    from nnftsmc_ros.learning.compensator import CompensatorDesign
    from nnftsmc_ros.control.simulate import build_plant
    from nnftsmc_ros.ros.live_link import LiveLink
    sc = load_scenario()
    comp = Compensator(ActorWeights.random(CompensatorDesign(), seed=0))
    host = ros.add(Node('controller_host', context=ros.context))
    key_file = generate_key(str(tmp_path / 'weights.key'))
    link = LiveLink(host, comp, send_every=250, exploration_sigma=0.05, seed=0,
                    key_file=key_file)
    trainer = make_trainer(ros, min_buffer=500, warm_updates=2000, updates_per_timer=25,
                           timer_period=0.01, publish_every=100, weights_key_file=key_file,
                           guard_own_rows=False)  # the link's swaps, not the guard's latency
    assert ros.spin_until(link.ready)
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
    print(link.status())
    assert link.accepted > 1 and link.sent > 10 and link.rejected == 0, link.status()
    assert versions[kill_at] > versions[0]
    assert len(set(versions[kill_at + 200:])) == 1  # nothing arrives after the trainer died
    assert np.all(np.isfinite(errors))
    assert errors[-1000:].max() < 0.05  # still controlling, with the last good actor


def test_live_link_gate_keeps_recent_transitions_and_refuses_forgeries(ros, tmp_path):
    """LiveLink: unsigned / wrong-key / insane weights change nothing; u* rows feed the check."""
    from nnftsmc_ros.learning.compensator import CompensatorDesign
    from nnftsmc_ros.learning.weights_auth import sign_layout
    from nnftsmc_ros.ros.live_link import LiveLink
    from nnftsmc_ros.ros.messages import weights_to_msg
    key_file = generate_key(str(tmp_path / 'weights.key'))
    key = load_key(key_file)
    untrained = ActorWeights.random(CompensatorDesign(), seed=0)
    comp = Compensator(untrained)
    host = ros.add(Node('controller_host', context=ros.context))
    link = LiveLink(host, comp, send_every=50, key_file=key_file, check_states=120)
    trained, _ = load_checkpoint(default_checkpoint_path())
    forged = ActorWeights(trained.layers, trained.feature_scale, trained.a_max, 10 ** 9)
    wrong = generate_key(str(tmp_path / 'other.key'))
    for msg in (weights_to_msg(forged), weights_to_msg(forged, key=load_key(wrong), epoch=9)):
        link._on_weights(msg)
    assert not link.ready() and link.version == 0 and link.rejected == 2
    link._on_weights(weights_to_msg(untrained, key=key, epoch=3))
    assert link.ready() and link.accepted == 1
    sc = load_scenario()
    law = build_law(sc, 'ddpg_nnftsmc', compensator=link.law_compensator)
    from nnftsmc_ros.control.simulate import build_plant
    plant = build_plant(sc)
    law.reset()
    for k in range(400):  # tick by tick, as the controller does
        t = k * sc.dt
        qd, dqd, ddqd = sc.reference.sample(t)
        x = plant.x
        plant.step(*law.compute(t, (x[0], x[1]), (x[2], x[3]), qd, dqd, ddqd))
        link.after_tick()
    recent, u_star = link.recent_states()
    assert recent.shape == (120, 10) and u_star.shape == (120, 2)
    data, dims = trained.to_flat()
    loud = data.copy()
    assert dims[2][0].startswith('j0/a_max')
    loud[dims[2][2]] = 1e6  # a_max of joint 1, N m
    link.offer(loud, sign_layout(key, loud, dims, 'trainer', 3))
    assert link.counts.get('a_max') == 1 and link.version == 0
    # The trained actor changes the actions a lot but tracks the recorded u* far better.
    v = link.offer(*_signed(trained, key, epoch=3))
    assert v.weights is not None and link.version == trained.version, v.reason


def _signed(weights, key, epoch):
    from nnftsmc_ros.learning.weights_auth import sign_layout
    data, dims = weights.to_flat()
    return data, sign_layout(key, data, dims, 'trainer', epoch)


def test_restarted_trainer_with_an_older_checkpoint_in_continues_upward(ros, tmp_path):
    """checkpoint_in older than checkpoint_out: the restarted node publishes the newest."""
    from nnftsmc_ros.learning.compensator import CompensatorDesign, save_checkpoint
    cin, cout = tmp_path / 'in.npz', tmp_path / 'out.npz'
    save_checkpoint(str(cin), ActorWeights.random(CompensatorDesign(), seed=1, version=10))
    newest = ActorWeights.random(CompensatorDesign(), seed=2, version=900)
    save_checkpoint(str(cout), newest, {'epoch': 123})
    trainer = make_trainer(ros, checkpoint_in=str(cin), checkpoint_out=str(cout))
    peer = ros.add(Peer(ros.context))
    assert ros.spin_until(lambda: peer.weights, timeout=5.0)
    assert peer.weights[-1].version == 900 and trainer.core.epoch > 123
    assert np.allclose(peer.weights[-1].to_flat()[0], newest.to_flat()[0], atol=1e-6)
    trainer.on_exit()
    saved, meta = load_checkpoint(str(cout))
    assert saved.version == 900 and meta['epoch'] == trainer.core.epoch


def test_trainer_diagnostics_report_rejected_inputs(ros):
    """/diagnostics: the trainer's counters as key/values; WARN once inputs were rejected."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nnftsmc_ros.names import DIAGNOSTICS_TOPIC
    trainer = make_trainer(ros, min_buffer=10000, diagnostics_period=0.05)
    peer = ros.add(Peer(ros.context))
    diags = []
    peer.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, diags.append, 10)
    assert ros.spin_until(lambda: diags)
    status = diags[-1].status[0]
    assert status.level == b'\x00' and 'trainer' in status.name
    assert {kv.key for kv in status.values} >= {'version', 'epoch', 'rejected', 'dropped_rows'}
    peer.send(np.full((5, 24), np.inf))
    assert ros.spin_until(lambda: trainer.core.counters['dropped_rows'] == 5)
    assert ros.spin_until(lambda: diags[-1].status[0].level == b'\x01')
    values = {kv.key: kv.value for kv in diags[-1].status[0].values}
    assert values['nonfinite_rows'] == '5' and 'dropped' in diags[-1].status[0].message


def test_live_link_waits_for_a_key_file_created_later(ros, tmp_path):
    """A controller started before the trainer created the key takes weights once it exists."""
    from nnftsmc_ros.learning.compensator import CompensatorDesign
    from nnftsmc_ros.ros.live_link import LiveLink
    from nnftsmc_ros.ros.messages import weights_to_msg
    path = str(tmp_path / 'later' / 'weights.key')
    w = ActorWeights.random(CompensatorDesign(), seed=0)
    host = ros.add(Node('controller_host', context=ros.context))
    link = LiveLink(host, Compensator(w), send_every=0, key_file=path)
    called = []
    link.on_ready(lambda: called.append(link.version))
    generate_key(str(tmp_path / 'elsewhere.key'))
    link._on_weights(weights_to_msg(w, key=load_key(str(tmp_path / 'elsewhere.key'))))
    assert not link.ready() and link.counts == {'no_key': 1} and 'cannot read' in \
        link.last_reason
    key = load_key(generate_key(path))
    link._on_weights(weights_to_msg(w, key=key, epoch=2))
    assert link.ready() and link.accepted == 1 and link.rejected == 1 and called == [0]
    link.on_ready(lambda: called.append('again'))  # already ready: called at once
    assert called == [0, 'again']


def test_timer_takes_every_queued_batch_before_a_burst(ros):
    """A burst first takes all batches received (not one per executor wait), none dropped."""
    trainer = Trainer(context=ros.context, parameter_overrides=[
        Parameter('weights_key_file', value=''), Parameter('min_buffer', value=10000),
        Parameter('transitions_allow_unsigned', value=True)])
    ros.nodes.append(trainer)  # never spun: only its timer callback is called, below
    peer = ros.add(Peer(ros.context))
    assert ros.spin_until(lambda: peer.pub.get_subscription_count() > 0)
    for _ in range(30):
        peer.send(np.zeros((100, 24)))
    assert peer.pub.wait_for_all_acked(Duration(seconds=5))  # all in the trainer's reader
    trainer._on_timer()
    assert trainer.core.counters['accepted'] == 30
    assert take_pending(trainer.transitions_sub) is None  # nothing left


def test_closed_loop_guard_parameters_and_yaml_defaults(ros, tmp_path):
    """guard:=closed_loop builds the rollout guard; a bad option stops the node with the reason."""
    import os
    from nnftsmc_ros.nodes.trainer import PARAMETERS
    import yaml
    scenario = os.path.join(os.path.dirname(__file__), '..', 'config', 'scenarios',
                            'paper_default.yaml')
    trainer = make_trainer(ros, guard='closed_loop', guard_draws=2, guard_window=0.5,
                           guard_scenarios=[scenario], guard_scenario_tolerance=0.2)
    core = trainer.core
    assert core.closed_loop is not None and core.guard_async is True
    assert [s.duration for s in core.closed_loop.scenarios] == [0.5, 0.5, 0.5]
    assert core.closed_loop.config.scenario_tolerance == 0.2
    status = core.status_dict()
    assert status['guard'] == 'closed_loop' and status['guard_pending'] is False
    with pytest.raises(ValueError, match='guard_window'):
        make_trainer(ros, guard='closed_loop', guard_window=-1.0)
    with pytest.raises(ValueError, match='guard must be one of'):
        make_trainer(ros, guard='rollouts')
    with open(os.path.join(os.path.dirname(__file__), '..', 'config', 'trainer.yaml'),
              'r', encoding='utf-8') as f:
        params = yaml.safe_load(f)['trainer']['ros__parameters']
    for name, value in params.items():  # the params file holds the node's defaults
        if name in PARAMETERS:
            assert value == PARAMETERS[name][0], name
    assert {'guard_draws', 'guard_async', 'timer_period'} <= set(params)
