"""
The trainer node: replay buffer and DDPG updates off the control loop; publishes actor weights.

A thin node over :class:`nnftsmc_ros.learning.online.OnlineTrainer` (buffers, held-out set,
phase schedule, guard, versions, checkpoints: see there and doc/ddpg.md).  Topics (standard
types only):

- subscribes ``transitions_topic`` (default ``/ddpg/transitions``,
  std_msgs/Float64MultiArray): batches of transition rows from the controller, layout of
  :mod:`nnftsmc_ros.learning.live`; a malformed message is rejected, non-finite or
  out-of-bounds rows are dropped (all counted, warned, throttled);
- publishes ``weights_topic`` (default ``/ddpg/actor_weights``, std_msgs/Float64MultiArray,
  reliable, transient local, depth 1, so a controller started later gets the latest): the flat
  weight vector of :meth:`nnftsmc_ros.learning.compensator.ActorWeights.to_flat` (version in
  ``data[2]``), signed with HMAC-SHA256 under the key of ``weights_key_file``
  (:mod:`nnftsmc_ros.learning.weights_auth`; the key file is created if missing), and
  re-signed with the current time every ``weights_heartbeat`` s, so that a controller
  starting now gets weights signed within its ``weights_max_age``;
- publishes ``~/status`` (std_msgs/String, strict JSON: NaN as null) after every training
  burst, and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every ``diagnostics_period``
  s: counters, version, epoch, phase, loss, rejected inputs, failed steps.

Training runs in a timer (``updates_per_timer`` gradient steps every ``timer_period`` s), never
in the controller's tick; a failing step is caught, counted and reported, and the node trains
on.  Accepted actors are published and saved to ``checkpoint_out`` (then and on shutdown).  If
the trainer dies, the controller keeps its current actor.  Parameter ``bags`` (string array)
preloads the replay with the transitions of bags of recorded runs
(:mod:`nnftsmc_ros.bags.dataset`; ``bags_scenario`` is the runs' scenario).

The arm is that of ``scenario_file`` (its ``robot:``, as for arm_sim and the controller;
empty: the paper's arm): one agent per joint, transition batches of another joint count
refused and counted, the closed-loop guard's draws for that arm; ``checkpoint_in: shipped``
starts from the arm's shipped checkpoint
(:func:`nnftsmc_ros.learning.compensator.default_checkpoint_path`; none shipped: fresh actors,
said in one line).  The file parameters (:data:`FILE_PARAMETERS`) name regular files only (a
bag also a folder): anything else (a FIFO, a device) is refused with one line, at start and
at a parameter set, and never opened.
"""

import json
import time

from nnftsmc_ros.bags.errors import BagError
from nnftsmc_ros.learning.arm_design import scenario_arm
from nnftsmc_ros.learning.compensator import default_checkpoint_path, WeightError
from nnftsmc_ros.learning.ddpg_config import DDPGConfig
from nnftsmc_ros.learning.online import ONLINE_DDPG, OnlineConfig, OnlineTrainer
from nnftsmc_ros.learning.weights_auth import default_key_path, ensure_key, load_key, \
    MAX_AGE_S
from nnftsmc_ros.log_text import describe_checkpoint
from nnftsmc_ros.names import EXECUTORS, TRAINER_NODE, TRANSITIONS_TOPIC, WEIGHTS_TOPIC
from nnftsmc_ros.param_values import check_regular_file
from nnftsmc_ros.ros.diagnostics import create_diagnostics_publisher, make_array, make_status
from nnftsmc_ros.ros.drain import drain
from nnftsmc_ros.ros.messages import msg_to_flat, weights_to_msg
from nnftsmc_ros.ros.qos import latched_qos
from nnftsmc_ros.ros.runtime import run_main
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter_service import ParameterService
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

_C, _D = OnlineConfig(), ONLINE_DDPG
#: The node's parameters: name -> (default, description).
PARAMETERS = {
    'scenario_file': ('', 'scenario of the arm trained for: its robot (empty: the paper arm); '
                      'also the default of bags_scenario'),
    'checkpoint_in': ('', "initial actors (npz); 'shipped': the arm's shipped checkpoint; "
                      'empty: fresh, untrained actors'),
    'checkpoint_out': ('', 'where to save the actors (npz); empty: do not save'),
    'resume_newest': (_C.resume_newest, 'checkpoint_out newer than checkpoint_in: resume from '
                      'it (versions continue above it in any case)'),
    'transitions_topic': (TRANSITIONS_TOPIC, 'transition batches from the controller'),
    'weights_topic': (WEIGHTS_TOPIC, 'published actor weights (transient local)'),
    'weights_key_file': (default_key_path(), 'HMAC key shared with the controllers (created '
                         'if missing); empty: publish unsigned weights'),
    'trainer_id': (TRAINER_NODE, 'id of this trainer in the weight MAC'),
    'weights_heartbeat': (5.0, 's between two re-signed publications of the latched weights '
                          "(below the controllers' weights_max_age)"),
    'transitions_allow_unsigned': (False, 'take unsigned transition batches (anyone on the '
                                   'DDS domain can then feed the trainer)'),
    'transitions_max_age': (MAX_AGE_S, 'take only batches signed within this many s of this '
                            'clock'),
    'max_actors': (_C.max_actors, 'transition sources tracked at most (the least recently '
                   'seen is dropped for a new one)'),
    'seed': (_C.seed, 'seed of the networks and of the replay sampling'),
    'buffer_size': (_C.buffer_size, 'replay capacity per joint (transitions)'),
    'batch_size': (_C.batch_size, 'minibatch size'),
    'min_buffer': (_C.min_buffer, 'transitions stored before training starts'),
    'timer_period': (0.05, 's between two training bursts'),
    'updates_per_timer': (10, 'gradient steps (both agents) per burst'),
    'publish_every': (_C.publish_every, 'publish (and save) the weights every this many steps'),
    'warm_updates': (_C.warm_updates, 'supervised warm-start steps before DDPG (0: pure DDPG)'),
    'critic_warmup': (_C.critic_warmup, 'DDPG steps with the actor frozen'),
    'gamma': (_D.gamma, 'discount of eq. 23'),
    'tau': (_D.tau, 'soft update rate of eq. 26'),
    'actor_lr': (_D.actor_lr, 'actor learning rate (eq. 25)'),
    'critic_lr': (_D.critic_lr, 'critic learning rate (eq. 24)'),
    'bc_weight': (_D.bc_weight, 'behaviour-cloning weight in the DDPG actor loss'),
    'grad_clip': (_D.grad_clip, 'max gradient norm of the actor and critic steps (0: off)'),
    'policy_delay': (_D.policy_delay, 'actor and target update every this many critic steps'),
    'target_noise': (_D.target_noise, 'clipped noise std on the target action (TD3; 0: off)'),
    'logit_bound': (_D.logit_bound, 'penalise actor pre-activations beyond +-this in the BC '
                    'losses, so a saturated tanh keeps a gradient (0: off)'),
    'q_normalise': (_D.q_normalise, 'divide the actor Q term by mean |Q| (TD3+BC scaling)'),
    'holdout_every': (_C.holdout_every, 'every n-th transition goes to the held-out set, not '
                      'the replay (0: no held-out set, no guard)'),
    'holdout_size': (_C.holdout_size, 'most recent held-out transitions kept per joint'),
    'guard': (_C.guard, 'publish a new actor only if it is not worse: bc (MSE to u* on the '
              'held-out set), q (critic value), both, closed_loop (headless rollouts on guard '
              'scenarios, learning/closed_loop_guard.py), off'),
    'guard_tolerance': (_C.guard_tolerance, 'relative slack of the guard (0: must not get '
                        'worse)'),
    'guard_rollback': (_C.guard_rollback, 'a DDPG actor the guard rejects restarts from the '
                       'published one'),
    'guard_draws': (_C.guard_draws, 'closed_loop: guard scenarios drawn (seeded) from the '
                    'training distribution, without its default-reference share'),
    'guard_seed': (_C.guard_seed, 'closed_loop: seed of the drawn guard scenarios'),
    'guard_window': (_C.guard_window, 'closed_loop: s of each guard rollout, from its start'),
    'guard_scenario_tolerance': (_C.guard_scenario_tolerance, 'closed_loop: relative slack '
                                 'of each scenario and joint cost (caps any one regression)'),
    'guard_metric_tolerance': (_C.guard_metric_tolerance, 'closed_loop: relative slack of '
                               'each of E_s, E_v, TV per joint on the guard_scenarios files'),
    'guard_own_rows': (True, 'bc, q, both: also refuse a candidate more than 0.05 RMS further '
                       "than the start actor from the u* of the trainer's own rollouts (the "
                       'start actor on the guard_draws scenarios: rows no source feeds)'),
    'guard_async': (True, "the guard's rollouts (closed_loop checks, guard_own_rows) in a "
                    'worker process: transitions, diagnostics and a stop are answered '
                    'meanwhile'),
    'diagnostics_period': (1.0, 's between two /diagnostics messages'),
    'threads': (1, 'torch threads'),
    'executor': ('single', f'executor: one of {EXECUTORS}'),
}


#: s between two progress lines while training goes on (changes are logged at once).
PROGRESS_PERIOD = 10.0

#: The parameters naming files: name -> whether a folder is fine too (a bag).  Anything but
#: a regular file (or folder) is refused at start and at a set (never opened: a FIFO blocks).
FILE_PARAMETERS = {'scenario_file': False, 'checkpoint_in': False, 'checkpoint_out': False,
                   'weights_key_file': False, 'bags_scenario': False, 'guard_scenarios': False,
                   'bags': True}
#: ``checkpoint_in`` value naming the arm's shipped checkpoint.
SHIPPED = 'shipped'


def check_file_parameter(name, value):
    """Return ``value`` (a path or a list of paths) of a file parameter; ValueError if bad."""
    for path in [value] if isinstance(value, str) else list(value or []):
        check_regular_file(name, str(path), folder_ok=FILE_PARAMETERS[name])
    return value


class Trainer(Node):
    """Feed transition messages to an OnlineTrainer; publish its signed weights and status."""

    #: A bag of ``bags`` that cannot be read: one line and exit 1 (run_main).
    START_ERRORS = (BagError,)

    def __init__(self, **kwargs):
        """Declare the parameters, build the OnlineTrainer and wire the topics."""
        # The parameter services come last, once the learner (torch) is built: a peer that
        # finds them is answered at once, not after the import (test_parameter_guard).
        services = kwargs.pop('start_parameter_services', True)
        super().__init__(TRAINER_NODE, start_parameter_services=False, **kwargs)
        for name, (default, text) in PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text))
        self.declare_parameter('bags', [], ParameterDescriptor(
            description='bags of recorded runs preloading the replay (bags/dataset)',
            dynamic_typing=True))
        self.declare_parameter('guard_scenarios', [], ParameterDescriptor(
            description='closed_loop: scenario files added to the drawn guard scenarios '
            '(cut to guard_window)', dynamic_typing=True))
        self.declare_parameter('bags_scenario', '', ParameterDescriptor(
            description='scenario YAML of the bagged runs (empty: paper_default)'))
        gp = lambda name: self.get_parameter(name).value  # noqa: E731
        for name in FILE_PARAMETERS:  # ValueError (one line) before any file is opened
            check_file_parameter(name, gp(name))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        ddpg = DDPGConfig(gamma=gp('gamma'), tau=gp('tau'), actor_lr=gp('actor_lr'),
                          critic_lr=gp('critic_lr'), bc_weight=gp('bc_weight'),
                          grad_clip=gp('grad_clip'), policy_delay=int(gp('policy_delay')),
                          target_noise=gp('target_noise'), q_normalise=bool(gp('q_normalise')),
                          logit_bound=gp('logit_bound'))
        ints = ('seed', 'buffer_size', 'batch_size', 'min_buffer', 'publish_every',
                'warm_updates', 'critic_warmup', 'holdout_every', 'holdout_size', 'max_actors')
        scenarios = gp('guard_scenarios')
        scenarios = [scenarios] if isinstance(scenarios, str) else list(scenarios or [])
        config = OnlineConfig(**{n: int(gp(n)) for n in ints}, guard=str(gp('guard')),
                              scenario_file=str(gp('scenario_file')),
                              guard_tolerance=float(gp('guard_tolerance')),
                              guard_rollback=bool(gp('guard_rollback')),
                              guard_draws=int(gp('guard_draws')),
                              guard_seed=int(gp('guard_seed')),
                              guard_scenarios=tuple(str(p) for p in scenarios if str(p)),
                              guard_window=float(gp('guard_window')),
                              guard_scenario_tolerance=float(gp('guard_scenario_tolerance')),
                              guard_metric_tolerance=float(gp('guard_metric_tolerance')),
                              guard_async=bool(gp('guard_async')),
                              guard_own_rows=bool(gp('guard_own_rows')),
                              resume_newest=bool(gp('resume_newest')),
                              transitions_max_age=float(gp('transitions_max_age')), ddpg=ddpg)
        config.validate()  # ValueError (one line) on a bad parameter
        self.key, self.trainer_id = None, str(gp('trainer_id'))
        key_file = gp('weights_key_file')
        if key_file:
            if ensure_key(key_file):
                self.get_logger().info(f'created the weights key file {key_file}')
            self.key = load_key(key_file)  # AuthError (one line) on a bad key file
        else:
            self.get_logger().warning('weights_key_file is empty: publishing unsigned weights '
                                      '(controllers take them only with weights_allow_unsigned)')
        self._last_warn = 0.0
        self.weights_pub = self.create_publisher(Float64MultiArray, gp('weights_topic'),
                                                 latched_qos())
        unsigned = bool(gp('transitions_allow_unsigned'))
        if unsigned:
            self.get_logger().warning('transitions_allow_unsigned: unsigned transition batches '
                                      'are taken (anyone on the DDS domain can feed them)')
        elif self.key is None:
            self.get_logger().warning('no key: every transition batch is refused (set '
                                      'weights_key_file, or transitions_allow_unsigned)')
        arm = scenario_arm(config.scenario_file)  # ScenarioError (a ValueError): one line
        checkpoint_in = self._checkpoint_in(str(gp('checkpoint_in')), arm)
        # torch (about 4 s of CPU) only now that every parameter is checked: a refused
        # parameter exits without it (the learner's agents import it, learning/online.py).
        import torch
        torch.set_num_threads(int(gp('threads')))
        self.core = OnlineTrainer(config, checkpoint_in, gp('checkpoint_out'),
                                  on_publish=self._publish, log=self._log, key=self.key,
                                  require_signed=not unsigned)
        self._last_weights = None
        start = describe_checkpoint(checkpoint_in) if checkpoint_in else 'untrained'
        start += f', {arm.label} ({arm.n} joints)'
        if gp('checkpoint_out'):
            self.get_logger().info(f'trainer: from {start}, version {self.core.version}; saves '
                                   f"the published actors to {gp('checkpoint_out')}")
        else:
            self.get_logger().warning(f'trainer: from {start}; checkpoint_out is empty: the '
                                      'learned actors are not saved (lost at the end)')
        self.status_pub = self.create_publisher(String, '~/status', 10)
        self.diag_pub = create_diagnostics_publisher(self)
        # Deep enough for a fleet: at N = 8 actors on 2 cores a depth of 100 overflowed while
        # the trainer was starved of CPU (57 batches lost, doc/fleet.md); 1,000 batches of
        # 100 rows are about 19 MB at most.
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.transitions_sub = self.create_subscription(
            Float64MultiArray, gp('transitions_topic'), self._on_transitions, qos)
        bags = gp('bags')
        bags = [bags] if isinstance(bags, str) else [str(b) for b in (bags or []) if str(b)]
        if bags:
            bags_arm = scenario_arm(gp('bags_scenario') or config.scenario_file)
            if bags_arm.label != arm.label:
                raise ValueError(f'bags_scenario is a scenario of {bags_arm.label}, the trainer '
                                 f'learns {arm.label} (scenario_file)')
            self.core.load_bags(bags, gp('bags_scenario') or None)
        self.updates_per_timer = int(gp('updates_per_timer'))
        self.timer = self.create_timer(float(gp('timer_period')), self._on_timer)
        self.status_timer = self.create_timer(max(0.01, float(gp('diagnostics_period'))),
                                              self._on_status)
        heartbeat = float(gp('weights_heartbeat'))
        if self.key is not None and heartbeat > 0.0:
            self.heartbeat_timer = self.create_timer(heartbeat, self._on_heartbeat)
        self.core.publish()
        if services:
            self._parameter_service = ParameterService(self)

    def _log(self, level, text):
        getattr(self.get_logger(), level)(text)

    def _checkpoint_in(self, value, arm):
        """Return the checkpoint_in path: 'shipped' is the arm's shipped file ('' if none)."""
        if value != SHIPPED:
            return value
        path = default_checkpoint_path(arm.robot)
        if path is None:
            self.get_logger().warning(f'checkpoint_in: no shipped checkpoint for {arm.label}: '
                                      'starting from fresh, untrained actors')
            return ''
        return path

    def _on_set_parameters(self, params):
        """Refuse a file parameter naming anything but a regular file (one line)."""
        for p in params:
            if p.name in FILE_PARAMETERS:
                try:
                    check_file_parameter(p.name, p.value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _publish(self, weights):
        """Publish weights signed now (the MAC covers the time: weights_auth)."""
        self._last_weights = weights
        self.weights_pub.publish(weights_to_msg(weights, key=self.key,
                                                trainer_id=self.trainer_id,
                                                epoch=self.core.epoch))

    def _on_heartbeat(self):
        """Re-sign the published weights with the current time (controllers' freshness)."""
        if self._last_weights is not None:
            try:
                self._publish(self._last_weights)
            except Exception:  # noqa: B902 - rclpy's RCLError once the context is shut down
                if self.context.ok():
                    raise

    def _on_transitions(self, msg):
        """Hand this and every other waiting transition batch to the OnlineTrainer."""
        self._ingest(msg)
        # The executor takes one message per cycle and every cycle runs a training burst:
        # take what else is waiting now (ros/drain.py), or a busy trainer falls behind.
        drain(self.transitions_sub, self._ingest)

    def _ingest(self, msg):
        """Hand a transition batch to the OnlineTrainer (which validates and counts)."""
        try:
            data, dims = msg_to_flat(msg)
        except (ValueError, TypeError) as exc:
            ok, reason = False, f'unreadable message: {exc}'
            self.core.counters['rejected'] += 1
        else:
            ok, reason = self.core.add_message(data, dims)
        if not ok or 'dropped' in reason:
            now = time.monotonic()
            if now - self._last_warn > 1.0:
                self._last_warn = now
                self.get_logger().warning(f'transition message: {reason}')

    def _on_timer(self):
        """Take the queued transitions, train a burst (failures are counted), publish status."""
        # An overdue training timer is ready at every executor wait: without this, a starved
        # trainer would take one batch per burst (ros/drain.py, doc/fleet.md *Faults*).
        drain(self.transitions_sub, self._ingest)
        self.core.step(self.updates_per_timer)
        self._log_progress()
        msg = String()
        msg.data = json.dumps(self.core.status_dict(), allow_nan=False)
        try:
            self.status_pub.publish(msg)
        except Exception:  # noqa: B902 - rclpy's RCLError once the context is shut down
            if self.context.ok():
                raise

    def _log_progress(self):
        """
        Log what changed: the published version, the phase, a guard verdict, an error.

        Also the first training update, and every :data:`PROGRESS_PERIOD` s while updates go
        on; each line gives the updates and transitions (and their change) and the loss.
        """
        c = self.core
        now = {'version': c.version, 'phase': c.phase, 'guard accepted': sum(c.guard_accepted),
               'guard rejected': sum(c.guard_rejected),
               'training errors': c.counters['training_errors']}
        counts = (c.updates, len(c.buffers[0]))
        clock = time.monotonic()
        before = getattr(self, '_progress', None)
        if before is None:
            self._progress = (now, counts, clock)
            return
        changed = ', '.join(f'{k} {before[0][k]} -> {v}' for k, v in now.items()
                            if v != before[0][k])
        if not changed and counts[0] > before[1][0] and (
                before[1][0] == 0 or clock - before[2] >= PROGRESS_PERIOD):
            changed = 'training' if before[1][0] else 'training started'
        if not changed:
            return
        loss = '' if c.last_loss != c.last_loss else f', loss {c.last_loss:.3g}'
        self.get_logger().info(f'{changed} ({counts[0]} updates, +{counts[0] - before[1][0]}; '
                               f'{counts[1]} transitions, +{counts[1] - before[1][1]}{loss})')
        self._progress = (now, counts, clock)

    def _on_status(self):
        level, text = self.core.health()
        msg = make_array([make_status(
            f'{self.get_name()}: online DDPG trainer', level, text,
            self.core.diagnostic_values(), self.trainer_id)], self.get_clock().now().to_msg())
        try:
            self.diag_pub.publish(msg)
        except Exception:  # noqa: B902 - rclpy's RCLError once the context is shut down
            if self.context.ok():
                raise

    def on_exit(self):
        """Stop the guard's worker (a job in flight is abandoned); save the last actors."""
        try:
            self.core.close(wait=False)
        except Exception as exc:  # noqa: B902 - the actors are saved whatever happened here
            self.get_logger().error(f'closed-loop guard: {exc}')
        try:
            self.core.save()
        except (OSError, WeightError) as exc:
            self.get_logger().error(f'could not save the checkpoint: {exc}')


def main(args=None):
    """Entry point of ``ros2 run nnftsmc_ros trainer``."""
    run_main(Trainer, args)


if __name__ == '__main__':
    main()
