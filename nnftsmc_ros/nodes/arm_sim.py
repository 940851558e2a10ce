"""
The arm_sim node: the core two-link plant behind ROS topics, lockstep or real time.

Topics (see doc/ros_graph.md):

- publishes ``/joint_states`` (sensor_msgs/JointState): position, velocity of sample k and,
  as effort, the torque applied over the step that ended at it; stamp = sim time k dt.
- publishes ``/clock`` (rosgraph_msgs/Clock): sim time, just after each state.
- subscribes ``/effort_controller/commands`` (std_msgs/Float64MultiArray [tau1, tau2], N m).
- publishes ``~/done`` (std_msgs/Bool, latched): True once sim time reaches the duration,
  False at start and after ``~/reset``.
- publishes ``~/watchdog`` (std_msgs/Bool, latched): True while the real-time watchdog holds
  the safe torque.
- publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, ~1 Hz): status ``arm_sim``.
- service ``~/reset`` (std_srvs/Trigger): back to the scenario's initial state, tick 0; clears
  a latched fault.

The loop itself (lockstep handshake, real-time schedule, watchdog, torque limits, faults,
record) is :class:`nnftsmc_ros.arm.sim_loop.ArmSimCore`; the parameters and their checks are
:mod:`nnftsmc_ros.arm.sim_params`; this node declares, translates and publishes.
"""

from array import array
import threading
import time

# First: the nodes package defers SIGINT / SIGTERM while the rest imports (slow).
from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.arm.sim_loop import ArmSimCore, FINISHED, PUBLISH, run_periodic
from nnftsmc_ros.arm.sim_params import (ARM_SIM_PARAMETERS, ParameterError, validate_parameters,
                                        validate_runtime_change)
from nnftsmc_ros.arm.start_gate import StartGate
from nnftsmc_ros.log_text import CountersSaid
from nnftsmc_ros.names import (ARM_SIM_DIAGNOSTIC_NAME, CLOCK_NAME, COMMANDS_NAME,
                               JOINT_STATES_NAME)
from nnftsmc_ros.ros.diagnostics import (arm_sim_joint_values, create_diagnostics_publisher,
                                         make_array, make_status)
from nnftsmc_ros.ros.intra_process import has_readers
from nnftsmc_ros.ros.messages import dt_to_ns, tick_to_stamp
from nnftsmc_ros.ros.qos import latched_qos, stream_qos
from nnftsmc_ros.ros.runtime import (apply_cpu_affinity, run_main, set_realtime_priority,
                                     wait_for_acks)
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger


class ArmSim(Node):
    """Simulate the arm of a scenario and exchange states and commands over ROS topics."""

    NODE_NAME = 'arm_sim'

    def __init__(self, **kwargs):
        """Declare and check the parameters, load the scenario and wire the topics."""
        super().__init__(self.NODE_NAME, **kwargs)
        for spec in ARM_SIM_PARAMETERS:  # types are the schema's: a wrong one gets a reason
            self.declare_parameter(spec.name, spec.default, ParameterDescriptor(
                description=spec.description, read_only=not spec.runtime, dynamic_typing=True))
        v = validate_parameters({s.name: self.get_parameter(s.name).value
                                 for s in ARM_SIM_PARAMETERS})
        self.params = v
        self.mode, self.reuse_messages = v['mode'], v['reuse_messages']
        path = v['scenario_file'] or default_scenario_path()
        self.scenario = load_scenario(path)
        self.core = ArmSimCore(self.scenario, self.mode, v['torque_limit'], v['command_timeout'],
                               v['watchdog_timeout'], v['watchdog_torque'], v['max_catch_up'],
                               v['warn_period'])
        self.plant, self.dt, self.steps = self.core.plant, self.scenario.dt, self.scenario.steps
        self.dt_ns = dt_to_ns(self.dt)
        self._counters_said = CountersSaid()  # log lines name the counters that changed
        self.gate = StartGate(v['start_requires_subscribers'], v['start_gate_settle'],
                              v['start_gate_timeout'])
        apply_cpu_affinity(self, list(v['cpu_affinity']))
        if v['realtime_priority'] > 0:
            set_realtime_priority(self, v['realtime_priority'])
        # Real time with the thread loop: the loop thread steps and publishes, the executor
        # thread takes commands and services; this lock keeps them apart.
        self._lock = threading.RLock()
        self._rt_thread, self._rt_running, self._rt_timer = None, False, None
        self._stop_at, self.stop_requested = None, False

        depth = v['qos_depth']
        self.state_pub = self.create_publisher(JointState, JOINT_STATES_NAME,
                                               stream_qos(v['publisher_depth'] or depth))
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_NAME,
                                               stream_qos(v['publisher_depth'] or 1))
        self.done_pub = self.create_publisher(Bool, '~/done', latched_qos())
        self.watchdog_pub = self.create_publisher(Bool, '~/watchdog', latched_qos())
        self.diag_pub = create_diagnostics_publisher(self)
        self.command_sub = self.create_subscription(Float64MultiArray, COMMANDS_NAME,
                                                    self._on_command, stream_qos(depth))
        self.reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._state_msg = self._new_state_msg()  # reused every tick (no allocation)
        self._state_stamp = self._state_msg.header.stamp  # its stamp, filled in place
        self._clock_msg, self._bool_msg = ClockMsg(), Bool()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._publish_flags()
        # Housekeeping at 20 Hz of steady time: start when connected, lockstep timeout.
        self._house_timer = self.create_timer(0.05, self._housekeeping, clock=self._steady)
        self._diag_timer = self.create_timer(v['diagnostics_period'], self.publish_diagnostics,
                                             clock=self._steady)
        self.get_logger().info(
            f'arm_sim: scenario {self.scenario.name!r} ({path}), mode {self.mode}, '
            f'dt {self.dt} s, {self.steps} steps, joints {list(self.core.joint_names)}, torque '
            f'limit {self.core.torque_limit} N m')

    # The core's state, under the names the tests and tools read.
    counters = property(lambda self: self.core.counters)
    k = property(lambda self: self.core.k)
    done = property(lambda self: self.core.done)
    applied = property(lambda self: self.core.applied)
    watchdog_torque = property(lambda self: self.core.safe_torque)
    watchdog_timeout = property(lambda self: self.core.watchdog.timeout)

    def _new_state_msg(self):
        msg = JointState()
        msg.name = list(self.core.joint_names)
        zeros = [0.0] * self.core.n
        msg.position, msg.velocity, msg.effort = zeros, list(zeros), list(zeros)
        return msg

    def _publish_bool(self, pub, value):
        self._bool_msg.data = bool(value)
        pub.publish(self._bool_msg)

    def _publish_flags(self):
        self._publish_bool(self.done_pub, False)
        self._publish_bool(self.watchdog_pub, False)

    def _drain(self):
        """Say what the core and the gate noted; publish ~/watchdog changes."""
        if not self.core.events and not self.gate.log:
            return
        log = self.get_logger()
        for level, text, flag in self.core.take_events() + self.gate.take_log():
            if level == 'error':  # one call site per severity (rclpy's logger insists)
                log.error(text)
            elif level == 'warning':
                log.warning(text)
            else:
                log.info(text)
            if flag and flag[0] == 'watchdog':
                self._publish_bool(self.watchdog_pub, flag[1])
            elif flag and flag[0] == 'fault':
                self.publish_diagnostics()

    def _act(self, action):
        if action == PUBLISH:
            self._publish_state()
        elif action == FINISHED:
            self._finish()
        self._drain()

    def _guarded(self, where, fn, *args):
        """Run a callback's body; an exception is counted and warned, the node goes on."""
        try:
            fn(*args)
        except Exception as exc:  # noqa: B902 - no input may stop the node
            if not self.context.ok():
                raise
            self.core.callback_error(where, exc, time.monotonic())
            self._drain()

    # ------------------------------------------------------------------ start and timers
    def _connected(self):
        return (self.state_pub.get_subscription_count() > 0
                and self.command_sub.get_publisher_count() > 0)

    def gate_missing(self):
        """Return the entries of the start gate not met yet (as written)."""
        return self.gate.missing(self.count_subscribers, lambda topic: [
            i.node_name for i in self.get_subscriptions_info_by_topic(topic)])

    def _housekeeping(self):
        self._guarded('housekeeping', self._housekeep)

    def _housekeep(self):
        """Start the run once connected; in lockstep, republish a state left unanswered."""
        now = time.monotonic()
        if self._stop_at is not None and now >= self._stop_at:
            self.stop_requested = True
        with self._lock:
            if self.core.running or self.core.done:
                self._act(self.core.poll(now))
                return
            if self.params['wait_for_controller'] and not self._connected():
                return
            open_ = self.gate.update(self.gate_missing() if self.gate else [], now)
            self._drain()
            if not open_:
                return
            self._act(self.core.start(now, gated=bool(self.gate)))
            if self.mode == 'realtime':
                self._start_realtime()

    def _start_realtime(self):
        if self.params['realtime_loop'] == 'timer':
            self._rt_timer = self.create_timer(self.dt, self._realtime_tick, clock=self._steady)
            return
        self._rt_running = True
        self._rt_thread = threading.Thread(target=self._realtime_loop, name='arm_sim_realtime',
                                           daemon=True)
        self._rt_thread.start()

    def _realtime_tick(self):
        with self._lock:
            self._guarded('real-time tick', lambda: self._act(
                self.core.realtime_tick(time.monotonic())))

    def _realtime_loop(self):
        """Sleep to the end of each period (steady clock), then step (the loop thread)."""
        def deadline():
            with self._lock:
                return None if self.core.done else self.core.schedule.deadline(self.core.k)
        try:
            run_periodic(deadline, self._realtime_tick,
                         lambda: self._rt_running and self.context.ok(),
                         self.params['realtime_spin'])
        except Exception:  # noqa: B902 - publishing into a context shut down under us
            if self.context.ok():
                raise

    def _stop_realtime(self):
        if self._rt_timer is not None:
            self._rt_timer.cancel()
            self.destroy_timer(self._rt_timer)
            self._rt_timer = None
        self._rt_running = False
        if self._rt_thread is not None and self._rt_thread is not threading.current_thread():
            self._rt_thread.join(timeout=1.0)
        self._rt_thread = None

    # ------------------------------------------------------------------ messages
    def _publish_state(self):
        """Publish /joint_states and /clock for the current tick k."""
        q, dq, tau = self.core.state()
        if self.reuse_messages:
            msg, stamp = self._state_msg, self._state_stamp
        else:
            msg = self._new_state_msg()
            stamp = msg.header.stamp
        tick_to_stamp(self.core.k, self.dt_ns, stamp)
        # In place, in the order of msg.name (the model's joints): n values each.
        msg.position[:], msg.velocity[:], msg.effort[:] = (array('d', q), array('d', dq),
                                                           array('d', tau))
        published = time.monotonic()
        self.state_pub.publish(msg)  # first: the controller's deadline runs from here
        if has_readers(self.clock_pub):  # composed lockstep: often nobody uses /clock
            clock = self._clock_msg.clock
            clock.sec, clock.nanosec = stamp.sec, stamp.nanosec
            self.clock_pub.publish(self._clock_msg)
        self.core.published(published)

    def _on_command(self, msg):
        with self._lock:
            self._guarded('command', self._command, msg.data)

    def _command(self, data):
        self._act(self.core.command(data, time.monotonic()))

    def _finish(self):
        """End the run: publish the final state, latch ~/done, write the record."""
        self._publish_state()
        self._rt_running = False
        if self._rt_timer is not None:
            self._rt_timer.cancel()
        if self.params['record_file']:  # before ~/done: the record exists once it is said
            self.write_record(self.params['record_file'])
        self._publish_bool(self.done_pub, True)
        wall = self.core.wall_s
        rate = self.core.k / wall if wall > 0 else float('nan')
        self.get_logger().info(f'run done: {self.core.k} ticks in {wall:.3f} s wall '
                               f'({rate:.0f} ticks/s), counters '
                               f'{self._counters_said(self.counters)}')
        if self.params['exit_on_done']:
            self._stop_at = time.monotonic() + 0.3  # the latched ~/done reaches subscribers

    def write_record(self, path):
        """Write rows 0..k-1 of the run to ``path`` (npz, written atomically)."""
        self.core.write_record(path)

    def publish_diagnostics(self):
        """Publish the arm_sim status on /diagnostics."""
        with self._lock:
            level, message, values = self.core.status()
            values.update(arm_sim_joint_values(self.core))
        status = make_status(ARM_SIM_DIAGNOSTIC_NAME, level, message, values,
                             hardware_id=self.scenario.name)
        self.diag_pub.publish(make_array([status], self.get_clock().now().to_msg()))

    def _on_set_parameters(self, params):
        """Check run-time changes with the schema; refuse with the reason, else apply."""
        try:
            new = {p.name: self.core.check_parameter(p.name,
                                                     validate_runtime_change(p.name, p.value))
                   for p in params}
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            for name, value in new.items():
                self.params[name] = value
                self.core.apply_parameter(name, value)
        return SetParametersResult(successful=True)

    def _on_reset(self, request, response):
        self._stop_realtime()
        with self._lock:
            self.core.begin_episode()  # not running: the housekeeping timer starts it
            self._stop_at = None
            self._publish_flags()
        response.success = True
        response.message = (f'reset to position {self.scenario.position} rad, velocity '
                            f'{self.scenario.velocity} rad/s, tick 0')
        self.get_logger().info(response.message)
        self.publish_diagnostics()
        return response

    def destroy_node(self):
        """Stop the real-time loop thread before the publishers go away."""
        self._stop_realtime()
        return super().destroy_node()

    def on_exit(self):
        """Stop the real-time loop; log the counters (while the context is still up)."""
        self._stop_realtime()
        if self.context.ok():
            wait_for_acks((self.state_pub, self.clock_pub, self.done_pub))
            self.get_logger().info(f'arm_sim stopping at tick {self.k}, counters '
                                   f'{self._counters_said(self.counters)}')


def main(args=None):
    """Run the arm_sim node (``ros2 run nnftsmc_ros arm_sim``)."""
    return run_main(ArmSim, args)


if __name__ == '__main__':
    main()
