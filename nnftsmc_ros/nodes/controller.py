"""
The controller node: a core control law answering every /joint_states (thin layer).

Tick logic (checks, timeline, law, fault latch, record): :mod:`nnftsmc_ros.control.step`
(the state's ``effort``, the torque arm_sim applied over the last step, feeds the time-delay
estimate of tde_nnftsmc / ddpg_nnftsmc);
parameters: :mod:`nnftsmc_ros.control.parameters`.  Per answered state (stamp k dt) it
publishes, in order, ``/effort_controller/commands`` (n torques, N m, in the order of the
model's joints), ``/reference`` (q_d rad, dq_d rad/s, the state's stamp) and ``~/state``
(``step.state_layout(n)``, the paper arm's :data:`STATE_LAYOUT`; not while a fault is latched).
Rejected states get no answer (counted, a throttled warning); a latched fault answers zero
torque until ``~/reset``.  ``/diagnostics`` every ``diagnostics_period`` s
(steady clock) and at once when a fault latches.

``done_topic`` (latched std_msgs/Bool, anyone on the domain may publish it) ends a run only at
the scenario's end time, read from the simulator's own stamps: a ``true`` counts once this
controller has answered a state of tick >= the scenario's steps in the current episode; one
that comes earlier (a forged one, or the real one overtaking the final state) waits for that
state (``done_early`` counts them), and ``false`` (arm_sim's reset) cancels it
(:mod:`nnftsmc_ros.control.end_of_run`, doc/threat_model.md).
"""

from array import array
import time

from nnftsmc_ros.arm.joint_trajectory import JointLimits, TrajectoryFollower, TrajectoryRefused
from nnftsmc_ros.arm.limits import MAX_VELOCITY
from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.end_of_run import EARLY, END, EndOfRun
from nnftsmc_ros.control.parameters import check_start, declarations
from nnftsmc_ros.control.state_check import MAX_POSITION, StampClock
from nnftsmc_ros.control.step import (COMMAND, ControllerStep, load_checkpoint_compensator,
                                      model_joint_names, REJECTED, REPEATED, SAFE)
from nnftsmc_ros.control.step import STATE_LAYOUT  # noqa: F401 - the paper arm's, for tests
from nnftsmc_ros.log_text import changed_counters, CountersSaid, describe_checkpoint
from nnftsmc_ros.names import (COMMANDS_NAME, CONTROLLER_STATE_POINTS,
                               CONTROLLER_STATE_PRIVATE, JOINT_STATES_NAME,
                               JOINT_TRAJECTORY_PRIVATE, REFERENCE_NAME, RESET_SERVICE_PRIVATE,
                               STATE_TOPIC_PRIVATE)
from nnftsmc_ros.ros.diagnostics import (controller_joint_values,
                                         create_diagnostics_publisher, make_array, make_status)
from nnftsmc_ros.ros.intra_process import has_readers
from nnftsmc_ros.ros.messages import dt_to_ns, ns_to_tick
from nnftsmc_ros.ros.qos import latched_qos, stream_qos
from nnftsmc_ros.ros.runtime import (apply_cpu_affinity, run_main, set_realtime_priority,
                                     wait_for_acks)
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint


def _live_design(scenario, checkpoint, compensator):
    """Return the u* design of a URDF arm's transitions (None: the paper arm's default)."""
    if getattr(scenario, 'robot', None) is None:
        return None
    from nnftsmc_ros.learning.arm_design import arm_design, arm_of
    from nnftsmc_ros.learning.compensator import load_checkpoint
    arm = arm_of(scenario)
    return arm_design(arm.n, arm.robot, compensator.weights, load_checkpoint(checkpoint)[1])


class Controller(Node):
    """Answer each /joint_states with one torque command computed by a core control law."""

    NODE_NAME = 'controller'

    def __init__(self, **kwargs):
        """Declare and check the parameters, build the tick logic and wire the topics."""
        super().__init__(self.NODE_NAME, **kwargs)
        settings = self._declare()
        self.reuse_messages = settings['reuse_messages']
        apply_cpu_affinity(self, settings['cpu_affinity'])
        if settings['realtime_priority'] > 0:
            set_realtime_priority(self, settings['realtime_priority'])
        path = settings['scenario_file'] or default_scenario_path()
        scenario = load_scenario(path)
        self.dt_ns = dt_to_ns(scenario.dt)
        compensator = version_of = self.link = None
        if settings['checkpoint']:
            compensator = load_checkpoint_compensator(scenario, settings['checkpoint'])
        if settings['learn_online']:
            if compensator is None:
                raise ValueError('learn_online needs a checkpoint (the actor to start from)')
            from nnftsmc_ros.ros.live_link import LiveLink
            self.link = LiveLink(self, compensator, settings['transitions_every'],
                                 settings['exploration_sigma'],
                                 design=_live_design(scenario, settings['checkpoint'],
                                                     compensator))
            compensator = self.link.law_compensator  # records a transition per tick
            version_of = lambda: self.link.version  # noqa: E731
        self.core = ControllerStep(scenario, settings['control_law'], self._gains, compensator,
                                   version_of, settings['fault_torque'],
                                   settings['max_state_age'], settings['max_loop_delay'],
                                   settings['saturation'])
        for name in ('publish_reference', 'publish_state', 'warn_period', 'record_file',
                     'exit_on_done'):
            setattr(self, name, settings[name])
        self._setup_trajectories(settings, scenario)
        self.stop_requested = False
        self.end_of_run = EndOfRun(scenario.steps)  # the final state's tick (stamp N dt)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        qos = stream_qos(settings['publisher_depth'] or settings['qos_depth'])
        self.command_pub = None  # learn_online: only once the trainer's weights passed the
        if self.link is not None:  # gate, so that arm_sim's start gate holds until then
            self.link.on_ready(lambda: self._make_command_pub(qos))
        else:
            self._make_command_pub(qos)
        self.reference_pub = self.create_publisher(JointState, REFERENCE_NAME, qos)
        self.state_pub = self.create_publisher(Float64MultiArray, STATE_TOPIC_PRIVATE, qos)
        self.diag_pub = create_diagnostics_publisher(self)
        self.state_sub = self.create_subscription(JointState, JOINT_STATES_NAME, self._on_state,
                                                  stream_qos(settings['qos_depth']))
        self.done_sub = self.create_subscription(Bool, settings['done_topic'], self._on_done,
                                                 latched_qos())
        self.reset_srv = self.create_service(Trigger, RESET_SERVICE_PRIVATE, self._on_reset)
        if settings['diagnostics_period'] > 0.0:
            self.create_timer(settings['diagnostics_period'], self.publish_diagnostics,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._make_messages()
        self._last_warn = {}
        self._counters_said = CountersSaid()  # log lines name the counters that changed
        self._reported = {}
        self._written_episode = None  # counters['episodes'] when the record was written
        loaded = (f", checkpoint {describe_checkpoint(settings['checkpoint'])}"
                  if settings['checkpoint'] else '')
        self.get_logger().info(f'controller: law {self.law_name}, scenario {scenario.name!r} '
                               f'({path}), dt {scenario.dt} s{loaded}')

    def _declare(self):
        """Declare every parameter; return the checked settings (ValueError: one line)."""
        params = declarations()
        for name, default, text, read_only, dynamic in params:
            descriptor = ParameterDescriptor(description=text, read_only=read_only,
                                             dynamic_typing=dynamic)
            try:
                self.declare_parameter(name, default, descriptor)
            except ParameterException as exc:
                raise ValueError(f'parameter {name}: {exc}') from None
        values = {name: self.get_parameter(name).value for name, *_ in params}
        settings, self._gains = check_start(values)
        return settings

    def __getattr__(self, name):
        """Read ``law``, ``law_name``, ``gains`` and ``counters`` from the tick logic."""
        if name in ('law', 'law_name', 'gains', 'counters') and 'core' in self.__dict__:
            return getattr(self.core, name)
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    def set_compensator(self, compensator, version=None):
        """Swap the ddpg_nnftsmc compensator at the next tick (see ControllerStep)."""
        self.core.set_compensator(compensator, version)

    def _on_set_parameters(self, params):
        """Validate run-time changes; on any bad value refuse all of them, law untouched."""
        ok, reason, plan = self.core.change({p.name: p.value for p in params})
        if not ok:
            return SetParametersResult(successful=False, reason=reason)
        for name in ('publish_reference', 'publish_state', 'warn_period'):
            if name in plan.settings:
                setattr(self, name, plan.settings[name])
        self._apply_trajectory_settings(plan.settings)
        if plan.rebuild or plan.gains_changed:
            self.get_logger().info(f'{plan.law_name} now with gains {plan.gains[plan.law_name]}'
                                   + (' (fresh state)' if plan.rebuild else ''))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ the tick
    def _make_command_pub(self, qos):
        self.command_pub = self.create_publisher(Float64MultiArray, COMMANDS_NAME, qos)

    def _make_messages(self):
        """Allocate the outgoing messages (once, or per tick without reuse_messages)."""
        self._command_msg = Float64MultiArray()
        n, layout = self.core.n, self.core.layout
        self._command_msg.data = [0.0] * n
        self._reference_msg = JointState()
        self._reference_msg.name = list(self.core.joint_names)
        self._reference_msg.position = [0.0] * n
        self._reference_msg.velocity = [0.0] * n
        self._diag_msg = Float64MultiArray()
        self._diag_msg.layout.dim = [MultiArrayDimension(
            label=','.join(layout), size=len(layout), stride=len(layout))]
        self._diag_msg.data = [0.0] * len(layout)

    def _warn(self, kind, text):
        if self._may_warn(kind):
            count = f' ({kind}={self.counters[kind]})' if kind in self.counters else ''
            self.get_logger().warning(f'{text}{count}')

    def _on_state(self, msg):
        """Check the state, compute the torque, publish command, reference and diagnostics."""
        try:
            self._answer(msg)
        except Exception as exc:  # noqa: B902 - a running node never dies on one message
            self.counters['callback_errors'] += 1
            self._warn('callback_errors', f'state callback failed: {type(exc).__name__}: {exc}')

    def _answer(self, msg):
        if self.link is not None and not self.link.ready():  # learn_online: trainer's weights
            self.counters['waiting_weights'] += 1
            self._warn('waiting_weights', 'no authenticated weights yet: state not answered')
            return
        core = self.core
        stamp = msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        now_ns = self.get_clock().now().nanoseconds if core.max_state_age > 0.0 else 0
        faulted = core.fault is not None
        k = ns_to_tick(stamp_ns, self.dt_ns) if core.stamps is None else 0
        ans = core.step(msg.name, msg.position, msg.velocity, k, stamp_ns, now_ns, msg.effort)
        if ans.kind == REJECTED:
            return self._warn(ans.reason.counter, ans.reason.text)
        # An answered tick; at the scenario's end time it runs a ``done`` that came early.
        if self.end_of_run.tick(ans.k, core.counters['episodes']):
            self._end_run()
        if ans.kind != REPEATED:
            self._publish_progress(stamp, ans)
        if ans.computed and self.link is not None:
            self.link.after_tick()
        if not self.reuse_messages:
            self._make_messages()
        # n torques, in the order of core.joint_names, in place
        self._command_msg.data[:] = array('d', ans.tau)
        self.command_pub.publish(self._command_msg)
        if ans.kind == REPEATED:
            return None
        core.record.mark_sent(ans.k, time.monotonic())
        if ans.kind == SAFE and not faulted:
            self.get_logger().error(f'fault latched, zero torque until ~/reset: {ans.reason}')
            self.publish_diagnostics()
        # /reference and ~/state are built only when some reader would get them
        # (intra_process.has_readers: always True between separate processes).
        if self.publish_reference and has_readers(self.reference_pub):
            ref = self._reference_msg
            ref.header.stamp = stamp
            qd, dqd = core.reference
            ref.position[:], ref.velocity[:] = array('d', qd), array('d', dqd)
            self.reference_pub.publish(ref)
        if ans.kind == COMMAND and self.publish_state and has_readers(self.state_pub):
            core.fill_state(self._diag_msg.data)
            self.state_pub.publish(self._diag_msg)
        return None

    # ------------------------------------------------------------------ trajectories, driver
    def _setup_trajectories(self, settings, scenario):
        """
        Wire the trajectory input, ``~/controller_state`` and the mode (doc/trajectories.md).

        Joint names: the ``joint_names`` parameter, else the model's; limits: the model's
        (``scenario.joint_limits`` where a model gives them, else the state bounds).
        """
        model = tuple(model_joint_names(scenario))
        joints = tuple(settings['joint_names']) or model
        if len(joints) != len(model):
            raise ValueError(f'joint_names: {len(joints)} names for the {len(model)} joints '
                             f'of the model ({list(model)})')
        self.mode = settings['mode']
        if self.mode == 'driver':
            dt = scenario.dt
            low, high = settings['min_period'] * dt, settings['max_period'] * dt
            if not 0.0 <= low < high:
                raise ValueError(f'min_period {settings["min_period"]} must be below '
                                 f'max_period {settings["max_period"]} (periods of dt)')
            self.core.use_stamps(StampClock(low, high, dt), joints)
        else:
            self.core.joint_names = joints
        n = len(joints)
        limits = getattr(scenario, 'joint_limits', None) or JointLimits.uniform(
            n, MAX_POSITION, MAX_VELOCITY)
        self.core.use_trajectories(TrajectoryFollower(
            joints, scenario.reference, limits, settings['allow_partial_joints_goal'],
            (settings['path_tolerance'],) * n, settings['trajectory_rate']),
            settings['hold_first_position'])
        self.controller_state_every = settings['controller_state_every']
        self._progress_ticks = 0
        self._aborted = None
        qos = stream_qos(settings['publisher_depth'] or settings['qos_depth'])
        self.controller_state_pub = self.create_publisher(JointTrajectory,
                                                          CONTROLLER_STATE_PRIVATE, qos)
        self._progress_msg = JointTrajectory()
        self._progress_msg.joint_names = list(joints)
        self._progress_msg.points = [JointTrajectoryPoint() for _ in CONTROLLER_STATE_POINTS]
        self.trajectory_sub = self.create_subscription(
            JointTrajectory, JOINT_TRAJECTORY_PRIVATE, self._on_trajectory, stream_qos(10))
        self.get_logger().info(
            f'mode {self.mode}, joints {list(joints)}; trajectories on '
            f'{self.trajectory_sub.topic_name}, progress on '
            f'{self.controller_state_pub.topic_name}')

    def _apply_trajectory_settings(self, settings):
        follower = self.core.follower
        if 'allow_partial_joints_goal' in settings:
            follower.allow_partial = settings['allow_partial_joints_goal']
        if 'path_tolerance' in settings:
            follower.path_tolerance = (settings['path_tolerance'],) * len(follower.joint_names)
        if 'trajectory_rate' in settings:
            follower.bucket.rate = settings['trajectory_rate']
        if 'controller_state_every' in settings:
            self.controller_state_every = settings['controller_state_every']

    def _on_trajectory(self, msg):
        """Validate a JointTrajectory and queue it; a refusal changes nothing (one line)."""
        try:
            points = [(p.positions, p.velocities, p.accelerations,
                       p.time_from_start.sec + p.time_from_start.nanosec * 1e-9)
                      for p in msg.points]
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            goal = self.core.submit_trajectory(msg.joint_names, points, stamp_ns,
                                               time.monotonic())
        except TrajectoryRefused as exc:
            if self._may_warn(exc.counter):
                self.get_logger().warning(f'trajectory {exc.text}')
            return
        except Exception as exc:  # noqa: B902 - a running node never dies on one message
            self.counters['callback_errors'] += 1
            self._warn('callback_errors', f'trajectory callback failed: {type(exc).__name__}: '
                       f'{exc}')
            return
        start = self.core.follower.pending[0]
        self.get_logger().info(f'trajectory accepted: {len(goal.times)} points ({goal.kind}), '
                               f'from t = {start:.3f} s to {start + goal.times[-1]:.3f} s')

    def _may_warn(self, kind):
        now = time.monotonic()
        if now - self._last_warn.get(kind, -1e300) >= self.warn_period:
            self._last_warn[kind] = now
            return True
        return False

    def _publish_progress(self, stamp, ans):
        """Every ``controller_state_every`` ticks: reference, feedback, error, output."""
        follower = self.core.follower
        if follower.aborted is not None and follower.aborted != self._aborted:
            self.get_logger().warning(f'trajectory aborted: {follower.aborted}')
        self._aborted = follower.aborted
        every = self.controller_state_every
        self._progress_ticks += 1
        if every <= 0 or self._progress_ticks % every or not has_readers(
                self.controller_state_pub):
            return
        msg = self._progress_msg
        msg.header.stamp = stamp
        ref, fb, err, out = msg.points
        (qd, dqd), ddqd = self.core.reference, self.core.reference_acceleration
        q, dq = self.core.measured
        ref.positions, ref.velocities, ref.accelerations = list(qd), list(dqd), list(ddqd)
        fb.positions, fb.velocities = list(q), list(dq)
        err.positions = [a - b for a, b in zip(qd, q)]
        err.velocities = [a - b for a, b in zip(dqd, dq)]
        out.effort = list(ans.tau)
        t_ns = int(round(self.core.now * 1e9))
        for point in msg.points:
            point.time_from_start.sec, point.time_from_start.nanosec = divmod(t_ns, 10**9)
        self.controller_state_pub.publish(msg)

    def _check_period(self):
        """Driver mode: warn while the measured period p50 is 25 % or more off dt."""
        if self.core.stamps is None:
            return
        p50, dt = self.core.stamps.summary()['period_p50'], self.core.dt
        if p50 != 'none' and abs(p50 - dt) >= 0.25 * dt and self._may_warn('period'):
            self.get_logger().warning(f"the driver's period p50 is {p50:.6f} s, the law's "
                                      f"dt {dt:g} s (the scenario's): its discrete parts "
                                      'assume dt')

    def publish_diagnostics(self):
        """Publish the counters, fault, law, compensator version and compute times."""
        self._check_period()
        level, message, values = self.core.status(self._reported)
        values.update(controller_joint_values(self.core))
        self._reported = dict(self.counters)
        status = make_status(f'{self.get_name()}: control loop', level, message, values)
        self.diag_pub.publish(make_array([status], self.get_clock().now().to_msg()))

    # ------------------------------------------------------------------ end of run, reset
    def _on_done(self, msg):
        """Follow ``done_topic``: end the run, but only at the scenario's end time."""
        said = self.end_of_run.done(bool(msg.data), self.counters['episodes'])
        if said == END:
            self._end_run()
        elif said == EARLY:
            self._warn('done_early', f'{self.end_of_run.early} done message(s) before the end of '
                       f'the run (tick {self.end_of_run.end_tick} not answered yet): waiting '
                       'for it')

    def _end_run(self):
        """End the run: log, write the record, stop with ``exit_on_done``."""
        self.get_logger().info(f'run done: {self.core.record.n} ticks answered, counters '
                               f'{self._counters_said(self.counters)}; loop delay (non-zero): '
                               f'{changed_counters(self.core.loop_summary())}')
        if self.record_file:
            self.write_record(self.record_file)
            self._written_episode = self.counters['episodes']
        if self.exit_on_done:
            self.stop_requested = True

    def write_record(self, path):
        """Write the episode's rows 0..n-1 to ``path`` (npz, written atomically)."""
        self.core.record.write(path, self.core.dt, self.law_name,
                               dict(self.counters, **self.core.loop_summary()))

    def _on_reset(self, request, response):
        self.core.reset()
        response.success = True
        response.message = f'{self.law_name} reset'
        return response

    def on_exit(self):
        """Write the record if the end of the run was missed; log the counters."""
        if (self.record_file and self._written_episode != self.counters['episodes']
                and self.core.record.n):
            self.write_record(self.record_file)
        if self.context.ok():
            link_pub = self.link.pub if self.link is not None else None  # last transitions
            acked = wait_for_acks([p for p in (self.command_pub, self.reference_pub,
                                               self.state_pub, link_pub) if p])
            sent = '' if self.link is None else (
                f', transitions sent: {self.link.sent} batches (seq 0..{self.link.seq - 1}), '
                f'{self.link.rows_sent} rows, '
                + ('all acknowledged' if acked else 'NOT all acknowledged in time'))
            self.get_logger().info('controller stopping, counters '
                                   f'{self._counters_said(self.counters)}{sent}')


def main(args=None):
    """Run the controller node (``ros2 run nnftsmc_ros controller``)."""
    return run_main(Controller, args)


if __name__ == '__main__':
    main()
