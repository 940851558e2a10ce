"""
The trainer node: replay buffer and DDPG updates off the control loop; publishes actor weights.

Topics (standard types only):

- subscribes ``~/transitions`` (default ``/ddpg/transitions``, std_msgs/Float64MultiArray):
  batches of transition rows from the controller, layout of :mod:`nnftsmc_ros.core.live`
  (``dim[0]`` = ('transition', n, 24 n), ``dim[1]`` = ('ddpg_transition_v1', 24, 24));
- publishes ``/ddpg/actor_weights`` (std_msgs/Float64MultiArray, reliable, transient local,
  depth 1, so a controller started later gets the latest): the flat weight vector of
  :meth:`nnftsmc_ros.core.compensator.ActorWeights.to_flat`, one ``MultiArrayDimension`` per
  block (label ``name:shape``, size, stride = offset); the version is ``data[2]``;
- publishes ``~/status`` (std_msgs/String, JSON): buffer size, updates, version, losses,
  counts of accepted and rejected messages.

Training runs in a timer (``updates_per_timer`` gradient steps every ``timer_period`` s), never
in the controller's tick.  The first ``warm_updates`` steps are the supervised warm start (the
actor regressed on the needed compensation u* carried by each transition, see doc/ddpg.md),
then DDPG (eq. 23-26) with the reward of :func:`nnftsmc_ros.core.live.reward`.  Weights are
published every ``publish_every`` updates with version = initial version + updates, and saved
to ``checkpoint_out`` (if set) then and on shutdown.  A malformed transition message is
rejected (counted, warned, throttled); the node carries on.  If the trainer dies, the
controller keeps its current actor.

Parameter ``bags`` (string array) preloads the replay with the transitions of bags of recorded
runs (:mod:`nnftsmc_ros.core.bag_dataset`; ``bags_scenario`` is the runs' scenario), so the
trainer can learn from bags alone, or from bags plus live transitions.
"""

import json
import time

from nnftsmc_ros.core.agent import DDPGAgent, DDPGConfig
from nnftsmc_ros.core.compensator import (ActorWeights, CompensatorDesign, load_checkpoint,
                                          OBS_DIM, save_checkpoint, WeightError)
from nnftsmc_ros.core.live import add_rows_to_buffers, unpack_transitions
from nnftsmc_ros.core.replay import ReplayBuffer
from nnftsmc_ros.nodes.common import EXECUTORS, latched_qos, run_main
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

WEIGHTS_TOPIC = '/ddpg/actor_weights'
TRANSITIONS_TOPIC = '/ddpg/transitions'


def weights_to_msg(weights, msg=None):
    """Return (or fill) a Float64MultiArray carrying :class:`ActorWeights`."""
    msg = msg or Float64MultiArray()
    data, dims = weights.to_flat()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = 0
    msg.data = data.tolist()
    return msg


def msg_to_flat(msg):
    """Return (data, dims) of a Float64MultiArray for the core's validators."""
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    return np.asarray(msg.data, dtype=np.float64), dims


class Trainer(Node):
    """Keep the replay buffers, train both joints' agents, publish versioned actor weights."""

    def __init__(self, **kwargs):
        """Declare the parameters, build the agents and wire the topics."""
        super().__init__('trainer', **kwargs)
        d = DDPGConfig()
        params = {
            'checkpoint_in': ('', 'initial actors (npz); empty: fresh, untrained actors'),
            'checkpoint_out': ('', 'where to save the actors (npz); empty: do not save'),
            'transitions_topic': (TRANSITIONS_TOPIC, 'transition batches from the controller'),
            'weights_topic': (WEIGHTS_TOPIC, 'published actor weights (transient local)'),
            'seed': (0, 'seed of the networks and of the replay sampling'),
            'buffer_size': (200000, 'replay capacity per joint (transitions)'),
            'batch_size': (256, 'minibatch size'),
            'min_buffer': (1000, 'transitions stored before training starts'),
            'timer_period': (0.05, 's between two training bursts'),
            'updates_per_timer': (10, 'gradient steps (both agents) per burst'),
            'publish_every': (200, 'publish (and save) the weights every this many steps'),
            'warm_updates': (1000, 'supervised warm-start steps before DDPG (0: pure DDPG)'),
            'critic_warmup': (500, 'DDPG steps with the actor frozen'),
            'gamma': (d.gamma, 'discount of eq. 23'),
            'tau': (d.tau, 'soft update rate of eq. 26'),
            'actor_lr': (3e-5, 'actor learning rate (eq. 25)'),
            'critic_lr': (d.critic_lr, 'critic learning rate (eq. 24)'),
            'bc_weight': (5.0, 'behaviour-cloning weight in the DDPG actor loss'),
            'threads': (1, 'torch threads'),
            'executor': ('single', f'executor: one of {EXECUTORS}'),
        }
        for name, (default, text) in params.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text))
        self.declare_parameter('bags', [], ParameterDescriptor(
            description='bags of recorded runs preloading the replay (core/bag_dataset)',
            dynamic_typing=True))
        self.declare_parameter('bags_scenario', '', ParameterDescriptor(
            description='scenario YAML of the bagged runs (empty: paper_default)'))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        import torch
        torch.set_num_threads(int(gp('threads')))
        self.design = CompensatorDesign()
        config = DDPGConfig(gamma=gp('gamma'), tau=gp('tau'), actor_lr=gp('actor_lr'),
                            critic_lr=gp('critic_lr'), bc_weight=gp('bc_weight'))
        seed = int(gp('seed'))
        self.agents = [DDPGAgent(OBS_DIM, 1, config, seed=seed + j) for j in range(2)]
        self.base_version = 0
        if gp('checkpoint_in'):
            weights, _ = load_checkpoint(gp('checkpoint_in'))
            for agent, layers in zip(self.agents, weights.layers):
                agent.load_actor_arrays(layers)
            self.base_version = weights.version
            self.design = CompensatorDesign(
                tuple(weights.feature_scale[0]), tuple(weights.a_max), self.design.kv,
                self.design.lambda_small, self.design.lambda_large, self.design.e_corner)
        self.scale = np.asarray(self.design.feature_scale, dtype=np.float64)
        self.buffers = [ReplayBuffer(int(gp('buffer_size')), OBS_DIM, 1, aux_dim=1,
                                     seed=seed + 20 + j) for j in range(2)]
        self.batch_size = int(gp('batch_size'))
        self.min_buffer = max(int(gp('min_buffer')), self.batch_size)
        self.updates_per_timer = int(gp('updates_per_timer'))
        self.publish_every = max(1, int(gp('publish_every')))
        self.warm_updates = int(gp('warm_updates'))
        self.critic_warmup = int(gp('critic_warmup'))
        self.checkpoint_out = gp('checkpoint_out')
        self.updates = 0
        self.accepted = self.rejected = self.dropped_rows = 0
        self.last_loss = float('nan')
        self._last_warn = 0.0
        self.weights_pub = self.create_publisher(Float64MultiArray, gp('weights_topic'),
                                                 latched_qos())
        self.status_pub = self.create_publisher(String, '~/status', 10)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.transitions_sub = self.create_subscription(
            Float64MultiArray, gp('transitions_topic'), self._on_transitions, qos)
        self.bag_reports = []
        bags = gp('bags')
        bags = [bags] if isinstance(bags, str) else [str(b) for b in (bags or []) if str(b)]
        if bags:
            self.load_bags(bags, gp('bags_scenario') or None)
        self.timer = self.create_timer(float(gp('timer_period')), self._on_timer)
        self.publish_weights()

    def load_bags(self, paths, scenario_path=None):
        """Preload the replay with the transitions of bags (raises BagError on a bad bag)."""
        from nnftsmc_ros.core.bag_dataset import load_bags
        from nnftsmc_ros.core.scenario import load_scenario
        rows, reports = load_bags(paths, load_scenario(scenario_path), self.design)
        for report in reports:
            self.get_logger().info(f'bag: {report.summary()}')
        self.bag_reports.extend(reports)
        if rows.shape[0]:
            self.add_rows(rows)
        return rows.shape[0]

    @property
    def version(self):
        """Return the version of the weights the trainer would publish now."""
        return self.base_version + self.updates

    def weights(self):
        """Return the current actors as :class:`ActorWeights`."""
        return ActorWeights.from_agents(self.agents, [self.design.feature_scale] * 2,
                                        self.design.a_max, self.version)

    def publish_weights(self):
        """Publish the current actors (latched) and save them if ``checkpoint_out`` is set."""
        weights = self.weights()
        self.weights_pub.publish(weights_to_msg(weights))
        if self.checkpoint_out:
            save_checkpoint(self.checkpoint_out, weights,
                            {'source': 'trainer node', 'updates': self.updates,
                             'transitions': len(self.buffers[0])})

    def _warn(self, text):
        now = time.monotonic()
        if now - self._last_warn > 1.0:
            self._last_warn = now
            self.get_logger().warning(text)

    def _on_transitions(self, msg):
        """Validate a transition batch and store it in both joints' buffers."""
        try:
            data, dims = msg_to_flat(msg)
            rows = unpack_transitions(data, dims)
        except (ValueError, TypeError) as exc:
            self.rejected += 1
            self._warn(f'rejected transition message: {exc}')
            return
        declared = msg.layout.dim[0].size
        self.dropped_rows += declared - rows.shape[0]
        self.accepted += 1
        if rows.shape[0] == 0:
            return
        self.add_rows(rows)

    def add_rows(self, rows):
        """Store raw transition rows (n, 24) with their reward (:func:`live.reward`)."""
        add_rows_to_buffers(self.buffers, rows, self.scale)

    def train_steps(self, n):
        """Run up to n gradient steps on both agents; return how many ran."""
        if len(self.buffers[0]) < self.min_buffer:
            return 0
        for _ in range(n):
            warm = self.updates < self.warm_updates
            if self.updates == self.warm_updates:
                for agent in self.agents:
                    agent.sync_targets()
            losses = []
            for agent, buf in zip(self.agents, self.buffers):
                batch = buf.sample(self.batch_size)
                if warm:
                    losses.append(agent.bc_update(batch.obs, batch.aux))
                else:
                    actor = self.updates - self.warm_updates >= self.critic_warmup
                    losses.append(agent.update(batch, update_actor=actor).critic_loss)
            self.last_loss = float(np.mean(losses))
            self.updates += 1
            if self.updates % self.publish_every == 0:
                self.publish_weights()
        return n

    def _on_timer(self):
        self.train_steps(self.updates_per_timer)
        msg = String()
        msg.data = json.dumps({'transitions': len(self.buffers[0]), 'updates': self.updates,
                               'version': self.version, 'loss': self.last_loss,
                               'phase': 'warm' if self.updates < self.warm_updates else 'ddpg',
                               'accepted': self.accepted, 'rejected': self.rejected,
                               'dropped_rows': self.dropped_rows})
        self.status_pub.publish(msg)

    def on_exit(self):
        """Save the last actors on shutdown (if ``checkpoint_out`` is set)."""
        if self.checkpoint_out:
            try:
                save_checkpoint(self.checkpoint_out, self.weights(),
                                {'source': 'trainer node', 'updates': self.updates})
            except (OSError, WeightError) as exc:
                self.get_logger().error(f'could not save {self.checkpoint_out}: {exc}')


def main(args=None):
    """Entry point of ``ros2 run nnftsmc_ros trainer``."""
    run_main(Trainer, args)


if __name__ == '__main__':
    main()
