"""
Online learning on Panda over ROS (issue 22): a controller and a trainer, 7 joints.

A controller with learn_online and a trainer learning that arm, as separate processes.  The
trainer (``scenario_file``: the Panda scenario) starts from untrained 7-joint actors,
publishes signed weight versions; the controller (lockstep with arm_sim) takes them through
its gate and its compensation follows: every transition row it sends carries the action
u_t = mu(Gamma_t) of one of the published actors (no exploration), and rows of the trained
versions differ from what the start actors would have done on the same states.
"""

import os

from nnftsmc_ros.harness.procs import stop_popens
from nnftsmc_ros.learning.arm_design import arm_design
from nnftsmc_ros.learning.compensator import ActorWeights, NumpyActors, save_checkpoint
from nnftsmc_ros.learning.live import row_width, split_rows, unpack_all_transitions
from nnftsmc_ros.learning.weights_auth import generate_key, load_key, verify
from nnftsmc_ros.ros.messages import msg_to_flat
import numpy as np
import pytest
from test_parameter_guard import start
import yaml

pytestmark = pytest.mark.processes

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


class Tap:
    """A node of the test's context recording weights, transitions and controller states."""

    def __init__(self, ros):
        """Subscribe to the weights (latched), the transitions and the controller's state."""
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        self.node = ros.add(Node('h22live_tap', context=ros.context))
        self.weights, self.batches, self.states = [], [], []
        latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(Float64MultiArray, '/ddpg/actor_weights',
                                      lambda m: self.weights.append(msg_to_flat(m)), latched)
        self.node.create_subscription(Float64MultiArray, '/ddpg/transitions',
                                      lambda m: self.batches.append(msg_to_flat(m)), reliable)
        self.node.create_subscription(Float64MultiArray, '/controller/state',
                                      lambda m: self.states.append(list(m.data)), 1000)


def test_panda_controller_learns_online_from_a_trainer(ros, tmp_path):
    key_file = generate_key(str(tmp_path / 'weights.key'))
    with open(os.path.join(ROOT, 'config', 'scenarios', 'panda_default.yaml'),
              encoding='utf-8') as f:
        data = yaml.safe_load(f)
    data['duration'] = 4.0
    scenario = str(tmp_path / 'panda_4s.yaml')
    with open(scenario, 'w', encoding='utf-8') as f:
        yaml.safe_dump(data, f)
    design = arm_design(7, 'panda')
    start_actors = ActorWeights.random(design, seed=3)
    checkpoint = str(tmp_path / 'untrained_panda.npz')
    save_checkpoint(checkpoint, start_actors, {})
    tap = Tap(ros)
    logs = {n: str(tmp_path / f'{n}.log') for n in ('trainer', 'controller', 'arm_sim')}
    common = ['-p', f'scenario_file:={scenario}', '-p', f'weights_key_file:={key_file}']
    procs = {'trainer': start('trainer', *common, '-p', f'checkpoint_in:={checkpoint}',
                              '-p', 'min_buffer:=300', '-p', 'batch_size:=64',
                              '-p', 'publish_every:=50', '-p', 'guard_own_rows:=false',
                              log=logs['trainer'])}
    assert ros.spin_until(lambda: tap.weights, timeout=120.0), open(logs['trainer']).read()
    procs['controller'] = start('controller', *common, '-p', 'control_law:=ddpg_nnftsmc',
                                '-p', f'checkpoint:={checkpoint}', '-p', 'learn_online:=true',
                                '-p', 'exploration_sigma:=0.0', '-p', 'exit_on_done:=true',
                                log=logs['controller'])
    procs['arm_sim'] = start('arm_sim', '-p', f'scenario_file:={scenario}',
                             '-p', 'exit_on_done:=true', log=logs['arm_sim'])
    try:
        done = ros.spin_until(lambda: procs['controller'].poll() is not None, timeout=400.0)
        ros.spin_for(1.0)
    finally:
        stop_popens(list(procs.values()), grace=5.0)
    texts = {n: open(p, encoding='utf-8', errors='replace').read() for n, p in logs.items()}
    assert done and procs['controller'].returncode == 0, texts['controller'][-3000:]
    assert 'Traceback' not in ''.join(texts.values())
    # Published: signed under the key, 7 actors each, the version rising.
    key = load_key(key_file)
    actors = {}
    for values, dims in tap.weights:
        weight_dims, trainer, _, _ = verify(key, values, dims)
        weights = ActorWeights.from_flat(values, weight_dims, n_joints=7)
        assert trainer == 'trainer' and weights.n_joints == 7
        actors[weights.version] = weights
    assert len(actors) >= 2 and max(actors) > 0, sorted(actors)
    # Accepted by the controller, and in force on its ticks (~/state compensator_version).
    assert 'accepted version 0' in texts['controller']
    trained = [v for v in actors if v > 0 and f'accepted version {v} ' in texts['controller']]
    assert trained, texts['controller'][-3000:]
    in_force = {int(state[-2]) for state in tap.states}
    assert in_force & set(trained), (sorted(in_force), trained)
    # The compensation follows the published actors: u_t = mu_version(Gamma_t), per row.
    rows = np.concatenate([unpack_all_transitions(values, dims, 7)
                           for values, dims in tap.batches])
    assert rows.shape[1] == row_width(7) == 84 and rows.shape[0] > 1000
    obs, u, _, _ = split_rows(rows)
    raw = obs.reshape(len(rows), -1)
    outputs = {v: NumpyActors(w).forward(raw) for v, w in actors.items()}
    explained = np.zeros(len(rows), dtype=bool)
    by_trained = np.zeros(len(rows), dtype=bool)
    for version, out in outputs.items():
        match = np.all(np.abs(out - u) < 1e-9, axis=1)
        explained |= match
        if version > 0:
            by_trained |= match
    # A weights version the tap missed (depth-1 history on the trainer's side) leaves its
    # rows unexplained; nearly all must be.
    assert explained.mean() > 0.9, explained.mean()
    assert by_trained.sum() > 100, by_trained.sum()
    change = np.abs(outputs[0][by_trained] - u[by_trained]).max(axis=0)
    print(f'panda online: versions published {sorted(actors)}, in force {sorted(in_force)}, '
          f'{len(rows)} rows, {explained.mean():.3f} explained, {by_trained.sum()} by trained '
          f'versions, max |u - u_start| per joint {np.round(change, 3).tolist()}')
    assert np.all(change > 1e-3), change  # every joint's compensation changed
