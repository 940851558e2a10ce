"""
The trainer node: replay buffer and DDPG updates off the control loop; publishes actor weights.

Topics (standard types only):

- subscribes ``~/transitions`` (default ``/ddpg/transitions``, std_msgs/Float64MultiArray):
  batches of transition rows from the controller, layout of :mod:`nnftsmc_ros.learning.live`
  (``dim[0]`` = ('transition', n, 24 n), ``dim[1]`` = ('ddpg_transition_v1', 24, 24));
- publishes ``/ddpg/actor_weights`` (std_msgs/Float64MultiArray, reliable, transient local,
  depth 1, so a controller started later gets the latest): the flat weight vector of
  :meth:`nnftsmc_ros.learning.compensator.ActorWeights.to_flat`, one ``MultiArrayDimension`` per
  block (label ``name:shape``, size, stride = offset); the version is ``data[2]``;
- publishes ``~/status`` (std_msgs/String, JSON): buffer size, updates, version, losses,
  counts of accepted and rejected messages.

Training runs in a timer (``updates_per_timer`` gradient steps every ``timer_period`` s), never
in the controller's tick.  The first ``warm_updates`` steps are the supervised warm start (the
actor regressed on the needed compensation u* carried by each transition, see doc/ddpg.md),
then DDPG (eq. 23-26) with the reward of :func:`nnftsmc_ros.learning.live.reward` (with a BC term,
TD3+BC Q scaling, clipped gradients, delayed actor updates and target smoothing, all
parameters).  Every ``publish_every`` updates the actors being trained are offered to the
guard (:meth:`Trainer.guard_check`): per joint, a candidate replaces the published actor only
if its MSE to the hindsight u* on held-out recent transitions (every ``holdout_every``-th row,
never replayed) is not worse than the published actor's; a rejected DDPG actor is reset to the
published one.  Only accepted actors are published (version = initial version + updates at
acceptance) and saved to ``checkpoint_out`` (if set), then and on shutdown; see doc/ddpg.md
for why (the unprotected DDPG phase degraded the actor online).  A malformed transition message is
rejected (counted, warned, throttled); the node carries on.  If the trainer dies, the
controller keeps its current actor.

Parameter ``bags`` (string array) preloads the replay with the transitions of bags of recorded
runs (:mod:`nnftsmc_ros.bags.dataset`; ``bags_scenario`` is the runs' scenario), so the
trainer can learn from bags alone, or from bags plus live transitions.
"""

import copy
import json
import time

from nnftsmc_ros.learning.agent import DDPGAgent, DDPGConfig
from nnftsmc_ros.learning.compensator import (ActorWeights, CompensatorDesign, load_checkpoint,
                                              OBS_DIM, save_checkpoint, WeightError)
from nnftsmc_ros.learning.live import add_rows_to_buffers, unpack_transitions
from nnftsmc_ros.learning.replay import ReplayBuffer
from nnftsmc_ros.learning.schedule import DDPG, PhaseSchedule, WARM
from nnftsmc_ros.names import EXECUTORS, GUARDS, TRANSITIONS_TOPIC, WEIGHTS_TOPIC
from nnftsmc_ros.ros.messages import msg_to_flat, weights_to_msg
from nnftsmc_ros.ros.qos import latched_qos
from nnftsmc_ros.ros.runtime import run_main
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String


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
            'warm_updates': (3000, 'supervised warm-start steps before DDPG (0: pure DDPG)'),
            'critic_warmup': (1000, 'DDPG steps with the actor frozen'),
            'gamma': (d.gamma, 'discount of eq. 23'),
            'tau': (d.tau, 'soft update rate of eq. 26'),
            'actor_lr': (1e-5, 'actor learning rate (eq. 25)'),
            'critic_lr': (d.critic_lr, 'critic learning rate (eq. 24)'),
            'bc_weight': (20.0, 'behaviour-cloning weight in the DDPG actor loss'),
            'grad_clip': (1.0, 'max gradient norm of the actor and critic steps (0: off)'),
            'policy_delay': (2, 'actor and target update every this many critic steps (TD3)'),
            'target_noise': (0.02, 'clipped noise std on the target action (TD3; 0: off)'),
            'logit_bound': (3.0, 'penalise actor pre-activations beyond +-this in the BC '
                            'losses, so a saturated tanh keeps a gradient (0: off)'),
            'q_normalise': (True, 'divide the actor Q term by mean |Q| (TD3+BC scaling)'),
            'holdout_every': (10, 'every n-th transition goes to the held-out set, not the '
                              'replay (0: no held-out set, no guard)'),
            'holdout_size': (5000, 'most recent held-out transitions kept per joint'),
            'guard': ('bc', 'publish a new actor only if it is not worse on the held-out '
                      'set: bc (MSE to u*), q (critic value), both, off'),
            'guard_tolerance': (0.0, 'relative slack of the guard (0: must not get worse)'),
            'guard_rollback': (True, 'a DDPG actor the guard rejects restarts from the '
                               'published one'),
            'threads': (1, 'torch threads'),
            'executor': ('single', f'executor: one of {EXECUTORS}'),
        }
        for name, (default, text) in params.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text))
        self.declare_parameter('bags', [], ParameterDescriptor(
            description='bags of recorded runs preloading the replay (bags/dataset)',
            dynamic_typing=True))
        self.declare_parameter('bags_scenario', '', ParameterDescriptor(
            description='scenario YAML of the bagged runs (empty: paper_default)'))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        import torch
        torch.set_num_threads(int(gp('threads')))
        self.design = CompensatorDesign()
        config = DDPGConfig(gamma=gp('gamma'), tau=gp('tau'), actor_lr=gp('actor_lr'),
                            critic_lr=gp('critic_lr'), bc_weight=gp('bc_weight'),
                            grad_clip=gp('grad_clip'), policy_delay=int(gp('policy_delay')),
                            target_noise=gp('target_noise'),
                            q_normalise=bool(gp('q_normalise')),
                            logit_bound=gp('logit_bound'))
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
        self.schedule = PhaseSchedule(int(gp('warm_updates')), int(gp('critic_warmup')))
        self.checkpoint_out = gp('checkpoint_out')
        self.holdout_every = max(0, int(gp('holdout_every')))
        self.holdout = [ReplayBuffer(max(1, int(gp('holdout_size'))), OBS_DIM, 1, aux_dim=1,
                                     seed=seed + 40 + j) for j in range(2)]
        self._rows_seen = 0
        self.guard = str(gp('guard'))
        if self.guard not in GUARDS:
            raise ValueError(f'guard must be one of {GUARDS}, not {self.guard!r}')
        self.guard_tolerance = float(gp('guard_tolerance'))
        self.guard_rollback = bool(gp('guard_rollback'))
        self.published = [copy.deepcopy(agent.actor) for agent in self.agents]
        self.warm_actors = None
        self.published_version = self.base_version
        self.guard_accepted = [0, 0]
        self.guard_rejected = [0, 0]
        self.guard_log = []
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
        from nnftsmc_ros.bags.dataset import load_bags
        from nnftsmc_ros.arm.scenario import load_scenario
        rows, reports = load_bags(paths, load_scenario(scenario_path), self.design)
        for report in reports:
            self.get_logger().info(f'bag: {report.summary()}')
        self.bag_reports.extend(reports)
        if rows.shape[0]:
            self.add_rows(rows, holdout=False)
        return rows.shape[0]

    @property
    def version(self):
        """Return the version of the published (accepted) weights."""
        return self.published_version

    @property
    def train_version(self):
        """Return the version the actors being trained would have (initial + updates)."""
        return self.base_version + self.updates

    @property
    def phase(self):
        """Return 'warm' (supervised warm start) or 'ddpg'."""
        return 'warm' if self.schedule.is_warm(self.updates) else 'ddpg'

    def weights(self):
        """Return the published (accepted) actors as :class:`ActorWeights`."""
        layers = [DDPGAgent.module_arrays(actor) for actor in self.published]
        return ActorWeights(layers, [self.design.feature_scale] * 2, self.design.a_max,
                            self.published_version)

    def training_weights(self):
        """Return the actors being trained (not necessarily accepted) as ActorWeights."""
        return ActorWeights.from_agents(self.agents, [self.design.feature_scale] * 2,
                                        self.design.a_max, self.train_version)

    def _meta(self):
        return {'source': 'trainer node', 'updates': self.updates,
                'transitions': len(self.buffers[0]), 'guard': self.guard,
                'guard_accepted': self.guard_accepted, 'guard_rejected': self.guard_rejected,
                'guard_log': self.guard_log[-50:]}

    def publish_weights(self):
        """Publish the published actors (latched) and save them if ``checkpoint_out`` is set."""
        weights = self.weights()
        self.weights_pub.publish(weights_to_msg(weights))
        if self.checkpoint_out:
            save_checkpoint(self.checkpoint_out, weights, self._meta())

    def holdout_scores(self, j, actor=None):
        """
        Return (MSE to u*, critic value) of an actor of joint j on the held-out transitions.

        ``actor`` defaults to the one being trained; (nan, nan) without held-out transitions.
        """
        buf = self.holdout[j]
        if len(buf) == 0:
            return float('nan'), float('nan')
        batch = buf.batch_at(np.arange(len(buf)))
        agent = self.agents[j]
        return (agent.actor_mse(batch.obs, batch.aux, actor),
                agent.critic_value(batch.obs, actor))

    def guard_check(self):
        """
        Offer the actors being trained for publication; return True if one was accepted.

        Per joint, the candidate replaces the published actor if the guard accepts it on the
        held-out transitions (both actors scored on the same, most recent ones): ``bc`` its
        MSE to the hindsight u* is not above the published actor's times (1 + tolerance);
        ``q`` (DDPG phase after the critic warm-up only; in the warm start it falls back to
        ``bc``) the critic's Q(Gamma, mu(Gamma)) is not below the published actor's minus
        tolerance |Q|; ``both`` both; ``off`` always.  With ``guard_rollback`` a rejected DDPG
        actor is reset to the published one (its optimiser state is kept).
        """
        last = self.schedule.phase(self.updates - 1)  # phase of the last update run
        ddpg = last != WARM  # the steps since the last check were DDPG
        critic_ready = last == DDPG
        if ddpg and not critic_ready:
            return False  # critic warm-up: the actors did not change
        tol = self.guard_tolerance
        any_accepted = False
        entry = {'updates': self.updates, 'phase': 'ddpg' if ddpg else 'warm'}
        for j, agent in enumerate(self.agents):
            mse_c, q_c = self.holdout_scores(j)
            mse_p, q_p = self.holdout_scores(j, self.published[j])
            bc_ok = not mse_c > mse_p * (1.0 + tol)  # nan (no held-out set): accept
            q_ok = not q_c < q_p - tol * abs(q_p)
            ok = {'off': True, 'bc': bc_ok,
                  'q': q_ok if critic_ready else bc_ok,
                  'both': bc_ok and (q_ok or not critic_ready)}[self.guard]
            entry[f'j{j + 1}'] = {'mse': mse_c, 'mse_published': mse_p, 'q': q_c,
                                  'q_published': q_p, 'accepted': bool(ok)}
            if self.warm_actors is not None:
                entry[f'j{j + 1}']['mse_warm_start'] = self.holdout_scores(
                    j, self.warm_actors[j])[0]
            if ok:
                self.published[j].load_state_dict(agent.actor.state_dict())
                self.guard_accepted[j] += 1
                any_accepted = True
            else:
                self.guard_rejected[j] += 1
                if ddpg and self.guard_rollback:
                    agent.actor.load_state_dict(self.published[j].state_dict())
                    agent.actor_target.load_state_dict(self.published[j].state_dict())
        self.guard_log.append(entry)
        if any_accepted:
            self.published_version = self.train_version
        return any_accepted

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

    def add_rows(self, rows, holdout=True):
        """
        Store raw transition rows (n, 24) with their reward (:func:`live.reward`).

        Every ``holdout_every``-th row (counted over the rows received live) goes to the
        held-out set of the guard instead of the replay; ``holdout=False`` (rows preloaded
        from bags) stores them all in the replay.
        """
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, rows.shape[-1])
        if holdout and self.holdout_every > 0:
            held = (self._rows_seen + np.arange(rows.shape[0])) % self.holdout_every == 0
            self._rows_seen += rows.shape[0]
            if held.any():
                add_rows_to_buffers(self.holdout, rows[held], self.scale)
            rows = rows[~held]
        if rows.shape[0]:
            add_rows_to_buffers(self.buffers, rows, self.scale)

    def train_steps(self, n):
        """Run up to n gradient steps on both agents; return how many ran."""
        if len(self.buffers[0]) < self.min_buffer:
            return 0
        for _ in range(n):
            k = self.updates
            warm = self.schedule.is_warm(k)
            if self.schedule.starts_ddpg(k):
                self._start_ddpg()
            losses = []
            for agent, buf in zip(self.agents, self.buffers):
                batch = buf.sample(self.batch_size)
                if warm:
                    losses.append(agent.bc_update(batch.obs, batch.aux))
                else:
                    losses.append(agent.update(batch, update_actor=self.schedule.trains_actor(k))
                                  .critic_loss)
            self.last_loss = float(np.mean(losses))
            self.updates += 1
            if self.updates % self.publish_every == 0 or self.schedule.ends_warm(k):
                if self.guard_check():
                    self.publish_weights()
        return n

    def _start_ddpg(self):
        """Sync the targets and keep the warm-start actors (the reference of the log)."""
        for agent in self.agents:
            agent.sync_targets()
        self.warm_actors = [copy.deepcopy(agent.actor) for agent in self.agents]

    def _on_timer(self):
        try:
            self.train_steps(self.updates_per_timer)
            msg = String()
            msg.data = json.dumps(self.status_dict())
            self.status_pub.publish(msg)
        except Exception:  # noqa: B902 - rclpy's RCLError once the context is shut down
            if self.context.ok():
                raise

    def status_dict(self):
        """Return the content of ``~/status``."""
        last = self.guard_log[-1] if self.guard_log else {}
        return {'transitions': len(self.buffers[0]), 'held_out': len(self.holdout[0]),
                'updates': self.updates, 'version': self.version,
                'train_version': self.train_version, 'loss': self.last_loss,
                'phase': self.phase, 'accepted': self.accepted, 'rejected': self.rejected,
                'dropped_rows': self.dropped_rows, 'guard': self.guard,
                'guard_accepted': self.guard_accepted, 'guard_rejected': self.guard_rejected,
                'guard_last': last}

    def on_exit(self):
        """Save the last actors on shutdown (if ``checkpoint_out`` is set)."""
        if self.checkpoint_out:
            try:
                save_checkpoint(self.checkpoint_out, self.weights(), self._meta())
            except (OSError, WeightError) as exc:
                self.get_logger().error(f'could not save {self.checkpoint_out}: {exc}')


def main(args=None):
    """Entry point of ``ros2 run nnftsmc_ros trainer``."""
    run_main(Trainer, args)


if __name__ == '__main__':
    main()
