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
- service ``~/reset`` (std_srvs/Trigger): back to the scenario's initial state, tick 0.

``mode: lockstep`` publishes state k, waits for the command answering it, integrates one dt
and publishes state k + 1 from inside the command callback.  ``mode: realtime`` integrates
every dt of wall time (steady clock) with the latest valid command held (ZOH).
"""

import json
import math
import os
import threading
import time

# First: nodes/common.py defers SIGINT / SIGTERM while the rest imports (slow).
from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.simulate import build_plant
from nnftsmc_ros.names import (CLOCK_TOPIC, COMMANDS_TOPIC, EXECUTORS, JOINT_NAMES,
                               JOINT_STATES_TOPIC, MODES)
from nnftsmc_ros.ros.messages import dt_to_ns, tick_to_stamp
from nnftsmc_ros.ros.qos import latched_qos, stream_qos
from nnftsmc_ros.ros.runtime import (apply_cpu_affinity, run_main, set_realtime_priority,
                                     wait_for_acks)
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import Trigger


def _descriptor(text, read_only=True):
    return ParameterDescriptor(description=text, read_only=read_only)


def parse_start_gate(entries):
    """
    Return the start gate ``[(text, topic, count, node)]`` of ``start_requires_subscribers``.

    An entry is ``TOPIC:N`` (at least N subscriptions on TOPIC), ``TOPIC@NODE`` (a
    subscription of the node named NODE) or ``TOPIC`` (at least one subscription).
    Raises ValueError for a malformed entry.
    """
    gate = []
    for text in entries or []:
        text = str(text).strip()
        if not text:
            continue
        topic, node, count = text, None, 1
        if '@' in text:
            topic, node = (part.strip() for part in text.split('@', 1))
            if not node:
                raise ValueError(f'start_requires_subscribers: {text!r} names no node')
        elif ':' in text:
            topic, number = (part.strip() for part in text.rsplit(':', 1))
            try:
                count = int(number)
            except ValueError:
                raise ValueError(f'start_requires_subscribers: {text!r} is not TOPIC:N with '
                                 'N an integer') from None
            if count < 1:
                raise ValueError(f'start_requires_subscribers: {text!r}: N must be >= 1')
        if not topic.startswith('/') or len(topic) < 2:
            raise ValueError(f'start_requires_subscribers: {text!r}: the topic must be an '
                             'absolute name (/name)')
        gate.append((text, topic, count, node))
    return gate


class ArmSim(Node):
    """Simulate the arm of a scenario and exchange states and commands over ROS topics."""

    NODE_NAME = 'arm_sim'

    def __init__(self, **kwargs):
        """Declare the parameters, load the scenario and wire the topics."""
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.declare_parameter
        p('scenario_file', '', _descriptor('scenario YAML; empty: the packaged paper_default'))
        p('mode', 'lockstep', _descriptor('lockstep | realtime'))
        p('torque_limit', 0.0, _descriptor(
            "clamp |tau| per joint, N m; 0: the scenario's plant.torque_limit (none if unset)"))
        p('command_timeout', 1.0, _descriptor(
            'lockstep: republish the state when no command came for this long, s'))
        p('watchdog_timeout', 0.05, _descriptor(
            'realtime: apply watchdog_torque when no valid command came for this long, s'))
        p('watchdog_torque', [0.0, 0.0], _descriptor('realtime: the safe torque, N m'))
        p('realtime_loop', 'thread', _descriptor(
            'realtime: thread (a loop sleeping to each period) | timer (an rclpy timer)'))
        p('realtime_spin', 0.0, _descriptor(
            'realtime thread: busy-wait the last this many s before each period instead of '
            'sleeping (the sleep wakes up late by 50-100 us or more); 0: sleep only'))
        p('realtime_priority', 0, _descriptor(
            'SCHED_FIFO priority 1-99 of all threads (needs CAP_SYS_NICE / root; falls back '
            'to nice -10, then nothing, with a warning); 0: normal scheduling'))
        affinity = _descriptor('CPUs this process may run on (os.sched_setaffinity), e.g. [0]; '
                               'empty: all')
        affinity.dynamic_typing = True
        p('cpu_affinity', [], affinity)
        p('gc_disable', False, _descriptor(
            'turn the garbage collector off while running (a young-generation collection '
            'every second from the housekeeping timer instead)'))
        p('max_catch_up', 10, _descriptor(
            'realtime: most missed periods stepped at once after a late wake-up'))
        p('wait_for_controller', True, _descriptor(
            'start only once /joint_states has a subscriber and the commands a publisher'))
        gate = _descriptor(
            'start gate: also wait for these subscriptions, entries TOPIC:N (at least N '
            'subscriptions, e.g. /joint_states:2) or TOPIC@NODE (a subscription of node NODE, '
            'e.g. /reference@recorder); empty: no gate')
        gate.dynamic_typing = True  # an empty list default would fix the type to BYTE_ARRAY
        p('start_requires_subscribers', [], gate)
        p('start_gate_settle', 0.25, _descriptor(
            'start gate: once met, wait this long more (s) so that the publishers of the other '
            'nodes match the new subscriptions too'))
        p('start_gate_timeout', 0.0, _descriptor(
            'start gate: start anyway (with a warning) after this long, s; 0: wait forever'))
        p('qos_depth', 1, _descriptor('history depth of /joint_states and the commands'))
        p('publisher_depth', 0, _descriptor(
            'history depth of the publishers of /joint_states and /clock (a slow reader such '
            'as a recorder loses what falls out of it); 0: qos_depth'))
        p('record_file', '', _descriptor(
            'write the run (npz) here when it ends; empty: do not record'))
        p('exit_on_done', False, _descriptor('stop the node once the run has ended'))
        p('warn_period', 1.0, _descriptor('minimum time between two warnings of a kind, s'))
        p('executor', 'events', _descriptor('events | single'))
        p('reuse_messages', True, _descriptor(
            'fill one preallocated message per topic (false: a new message per tick)'))
        gp = self.get_parameter
        self.reuse_messages = bool(gp('reuse_messages').value)
        self.mode = gp('mode').value
        if self.mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        if gp('executor').value not in EXECUTORS:
            raise ValueError(f'executor must be one of {EXECUTORS}, got {gp("executor").value!r}')
        path = gp('scenario_file').value or default_scenario_path()
        self.scenario = load_scenario(path)
        self.plant = build_plant(self.scenario)
        limit = float(gp('torque_limit').value)
        if not math.isfinite(limit) or limit < 0.0:
            raise ValueError(f'torque_limit must be finite and >= 0, got {limit!r}')
        if limit > 0.0:
            self.plant.torque_limit = limit
        self.dt = self.scenario.dt
        self.dt_ns = dt_to_ns(self.dt)
        self.steps = self.scenario.steps
        self.command_timeout = float(gp('command_timeout').value)
        self.watchdog_timeout = float(gp('watchdog_timeout').value)
        safe = [float(v) for v in gp('watchdog_torque').value]
        if len(safe) != 2 or not all(math.isfinite(v) for v in safe):
            raise ValueError(f'watchdog_torque must be 2 finite numbers, got {safe!r}')
        self.watchdog_torque = self.plant.clamp(*safe)
        self.record_file = gp('record_file').value
        self.exit_on_done = bool(gp('exit_on_done').value)
        self.warn_period = float(gp('warn_period').value)
        self.max_catch_up = max(1, int(gp('max_catch_up').value))
        self.realtime_loop = gp('realtime_loop').value
        self.realtime_spin = max(0.0, float(gp('realtime_spin').value))
        self.realtime_priority = int(gp('realtime_priority').value)
        apply_cpu_affinity(self, gp('cpu_affinity').value)
        if self.realtime_priority > 0:
            set_realtime_priority(self, self.realtime_priority)
        self.start_gate = parse_start_gate(gp('start_requires_subscribers').value)
        self.start_gate_settle = max(0.0, float(gp('start_gate_settle').value))
        self.start_gate_timeout = max(0.0, float(gp('start_gate_timeout').value))
        self._gate_since = None  # steady s when the gate was first met
        self._gated = False  # this run started through the gate
        self._gate_wait_start = None
        self._gate_logged = -math.inf
        if self.realtime_loop not in ('thread', 'timer'):
            raise ValueError(f'realtime_loop must be thread or timer, got {self.realtime_loop!r}')
        # Real time with the thread loop: the loop thread steps and publishes, the executor
        # thread takes commands and services; this lock keeps them apart.
        self._lock = threading.RLock()
        self._rt_thread = None
        self._rt_running = False
        self._stop_at = None
        self.stop_requested = False

        depth = int(gp('qos_depth').value)
        pub_depth = int(gp('publisher_depth').value) or depth
        self.state_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC,
                                               stream_qos(pub_depth))
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC,
                                               stream_qos(int(gp('publisher_depth').value) or 1))
        self.done_pub = self.create_publisher(Bool, '~/done', latched_qos())
        self.watchdog_pub = self.create_publisher(Bool, '~/watchdog', latched_qos())
        self.command_sub = self.create_subscription(
            Float64MultiArray, COMMANDS_TOPIC, self._on_command,
            stream_qos(depth))
        self.reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)

        # Messages reused every tick (no per-tick message allocation).
        self._state_msg = self._new_state_msg()
        self._clock_msg = ClockMsg()
        self._bool_msg = Bool()

        self.counters = {'states': 0, 'commands': 0, 'rejected_length': 0,
                         'rejected_nonfinite': 0, 'clamped': 0, 'ignored_not_running': 0,
                         'republished': 0, 'duplicates_dropped': 0, 'watchdog_trips': 0,
                         'watchdog_ticks': 0, 'late_ticks': 0, 'dropped_periods': 0}
        self._last_warn = {}
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._started = False
        self._begin_episode()
        # Housekeeping at 20 Hz of steady time: start when connected, lockstep timeout.
        self._house_timer = self.create_timer(0.05, self._housekeeping, clock=self._steady)
        self._rt_timer = None
        self.get_logger().info(
            f'arm_sim: scenario {self.scenario.name!r} ({path}), mode {self.mode}, '
            f'dt {self.dt} s, {self.steps} steps, torque limit {self.plant.torque_limit}')

    # ------------------------------------------------------------------ episode bookkeeping
    def _begin_episode(self):
        """Reset the plant, the tick counter and the record for a new episode."""
        self.plant.reset(self.scenario.position, self.scenario.velocity)
        self.k = 0
        self.done = False
        self.applied = (0.0, 0.0)
        self._awaiting = False
        self._last_publish = None
        # Lockstep republish bookkeeping: the last command taken and the duplicates of it
        # that may still come (one per republish of tick _dup_tick).
        self._last_tau = None
        self._dup_tick, self._dup_budget = -1, 0
        n = self.steps + 1
        self._rec = np.full((n, 7), np.nan)  # t, q1, q2, dq1, dq2, tau1, tau2 (row k)
        self._rt_rec = np.full((n, 3), np.nan)  # on_time, latency_s, watchdog
        # Steady-clock times (time.monotonic, s): state k published, step k begun; and the
        # arrival of every valid command (for the benchmark's latency pairing).
        self._times = np.full((n + 1, 2), np.nan)
        self._arrivals = np.full(2 * n + 16, np.nan)
        self._n_arrivals = 0
        self._wall_start = None
        self._wall_s = 0.0
        # Real time: the latest valid command and when it came (steady s).
        self._command = None
        self._command_time = None
        self._fresh = False
        self._first_command_latency = None
        self._watchdog_active = False
        self._publish_bool(self.done_pub, False)
        self._publish_bool(self.watchdog_pub, False)

    @staticmethod
    def _new_state_msg():
        msg = JointState()
        msg.name = list(JOINT_NAMES)
        msg.position = [0.0, 0.0]
        msg.velocity = [0.0, 0.0]
        msg.effort = [0.0, 0.0]
        return msg

    def _publish_bool(self, pub, value):
        self._bool_msg.data = bool(value)
        pub.publish(self._bool_msg)

    def _warn(self, kind, text):
        """Log a warning at most once per ``warn_period`` per kind."""
        now = time.monotonic()
        if now - self._last_warn.get(kind, -math.inf) >= self.warn_period:
            self._last_warn[kind] = now
            self.get_logger().warning(f'{text} (counters: {self.counters})')

    def _connected(self):
        return (self.state_pub.get_subscription_count() > 0
                and self.command_sub.get_publisher_count() > 0)

    def _housekeeping(self):
        """Start the run once connected; in lockstep, republish a state left unanswered."""
        if self._stop_at is not None and time.monotonic() >= self._stop_at:
            self.stop_requested = True
        if not self._started:
            if self.get_parameter('wait_for_controller').value and not self._connected():
                return
            if not self._gate_open():
                return
            self._gated = bool(self.start_gate)
            self._started = True
            self._wall_start = time.perf_counter()
            if self.mode == 'lockstep':
                self._publish_state()
            else:
                self._start_realtime()
            return
        if self.mode != 'lockstep' or not self._awaiting or self.done:
            return
        # Until the first command, retry every 0.1 s (discovery may still be going on).
        # (With a start gate the controller is known to be there: no early retries, which
        # would put a second state 0 into the bag.)
        timeout = self.command_timeout if (self._last_tau is not None or self._gated) else min(
            0.1, self.command_timeout)
        if time.monotonic() - self._last_publish > timeout:
            self.counters['republished'] += 1
            if self._last_tau is not None:
                self._warn('timeout', f'no command for state {self.k} within '
                           f'{self.command_timeout} s: publishing it again')
            if self._dup_tick != self.k:
                self._dup_tick, self._dup_budget = self.k, 0
            self._dup_budget += 1
            self._publish_state()

    def gate_missing(self):
        """Return the entries of the start gate not met yet (as written)."""
        missing = []
        for text, topic, count, node in self.start_gate:
            if node is None:
                if self.count_subscribers(topic) < count:
                    missing.append(text)
            elif not any(info.node_name == node
                         for info in self.get_subscriptions_info_by_topic(topic)):
                missing.append(text)
        return missing

    def _gate_open(self):
        """Return whether the start gate is met (and settled), or timed out."""
        if not self.start_gate:
            return True
        now = time.monotonic()
        if self._gate_wait_start is None:
            self._gate_wait_start = now
        missing = self.gate_missing()
        if not missing:
            if self._gate_since is None:
                self._gate_since = now
                self.get_logger().info(
                    f'start gate met ({", ".join(e[0] for e in self.start_gate)}); starting in '
                    f'{self.start_gate_settle:g} s')
            return now - self._gate_since >= self.start_gate_settle
        self._gate_since = None
        waited = now - self._gate_wait_start
        if self.start_gate_timeout > 0.0 and waited >= self.start_gate_timeout:
            self.get_logger().warning(
                f'start gate: still missing {", ".join(missing)} after '
                f'{self.start_gate_timeout:g} s; starting anyway')
            self.start_gate = []
            return True
        if now - self._gate_logged >= 5.0:
            self._gate_logged = now
            self.get_logger().info(f'start gate: waiting for {", ".join(missing)}')
        return False

    def _start_realtime(self):
        with self._lock:
            self._publish_state()
            self._rt_start = time.monotonic()
        if self.realtime_loop == 'timer':
            self._rt_timer = self.create_timer(self.dt, self._realtime_tick, clock=self._steady)
            return
        self._rt_running = True
        self._rt_thread = threading.Thread(target=self._realtime_loop, name='arm_sim_realtime',
                                           daemon=True)
        self._rt_thread.start()

    def _realtime_loop(self):
        """Sleep to the end of each period (steady clock), then step."""
        spin = self.realtime_spin
        monotonic = time.monotonic
        while self._rt_running and self.context.ok():
            with self._lock:
                if self.done:
                    break
                target = self._rt_start + (self.k + 1) * self.dt
            delay = target - monotonic() - spin
            if delay > 0.0:
                time.sleep(delay)
            if spin > 0.0:
                while monotonic() < target:  # busy-wait the rest: no late wake-up
                    pass
            with self._lock:
                if not self._rt_running:
                    break
                try:
                    self._realtime_tick()
                except Exception:  # noqa: B902 - publishing into a context shut down under us
                    if self.context.ok():
                        raise
                    break

    def _stop_realtime(self):
        if self._rt_timer is not None:
            self._rt_timer.cancel()
            self.destroy_timer(self._rt_timer)
            self._rt_timer = None
        self._rt_running = False
        if self._rt_thread is not None and self._rt_thread is not threading.current_thread():
            self._rt_thread.join(timeout=1.0)
        self._rt_thread = None

    # ------------------------------------------------------------------ state out
    def _publish_state(self):
        """Publish /joint_states and /clock for the current tick k."""
        x = self.plant.x
        msg = self._state_msg if self.reuse_messages else self._new_state_msg()
        tick_to_stamp(self.k, self.dt_ns, msg.header.stamp)
        pos, vel, eff = msg.position, msg.velocity, msg.effort
        pos[0], pos[1] = x[0], x[1]
        vel[0], vel[1] = x[2], x[3]
        eff[0], eff[1] = self.applied
        published = time.monotonic()
        self.state_pub.publish(msg)  # first: the controller's deadline runs from here
        self._clock_msg.clock.sec = msg.header.stamp.sec
        self._clock_msg.clock.nanosec = msg.header.stamp.nanosec
        self.clock_pub.publish(self._clock_msg)
        self.counters['states'] += 1
        self._last_publish = published
        if self.k < len(self._times) and self._times[self.k, 0] != self._times[self.k, 0]:
            self._times[self.k, 0] = self._last_publish  # first publication of tick k
        self._awaiting = True
        self._fresh = False

    # ------------------------------------------------------------------ command in
    def _validate(self, data):
        """Return (tau1, tau2) from a command's data, or None (rejected, counted, warned)."""
        if len(data) != 2:
            self.counters['rejected_length'] += 1
            self._warn('length', f'rejected a command of length {len(data)} (expected 2)')
            return None
        tau1, tau2 = data[0], data[1]
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            self.counters['rejected_nonfinite'] += 1
            self._warn('nonfinite', f'rejected a non-finite command ({tau1}, {tau2})')
            return None
        limit = self.plant.torque_limit
        if limit is not None and (abs(tau1) > limit or abs(tau2) > limit):
            self.counters['clamped'] += 1
            self._warn('clamp', f'command ({tau1}, {tau2}) clamped to +/-{limit} N m')
        return tau1, tau2

    def _on_command(self, msg):
        with self._lock:
            self._take_command(msg)

    def _take_command(self, msg):
        if self.done or not self._started:
            self.counters['ignored_not_running'] += 1
            return
        tau = self._validate(msg.data)
        if tau is None:
            return
        self.counters['commands'] += 1
        if self._n_arrivals < len(self._arrivals):
            self._arrivals[self._n_arrivals] = time.monotonic()
            self._n_arrivals += 1
        if self.mode == 'realtime':
            self._command = tau
            self._command_time = time.monotonic()
            if not self._fresh:
                self._fresh = True
                self._first_command_latency = self._command_time - self._last_publish
            return
        if not self._awaiting:
            return  # a second answer to a state already integrated
        if (self._dup_budget > 0 and self._dup_tick == self.k - 1 and tau == self._last_tau):
            # The controller's second answer to a state published twice, not an answer to
            # this one: drop it (at most once per republish).
            self._dup_budget -= 1
            self.counters['duplicates_dropped'] += 1
            return
        self._awaiting = False
        self._last_tau = tau
        self._advance(tau)
        if not self.done:
            self._publish_state()

    # ------------------------------------------------------------------ integration
    def _advance(self, tau):
        """Hold tau over [t_k, t_k+1), integrate, record row k; end the run at the duration."""
        k = self.k
        x = self.plant.x
        if k < len(self._times):
            self._times[k, 1] = time.monotonic()
        try:
            applied = self.plant.step(tau[0], tau[1])
        except ValueError as exc:  # cannot happen after _validate; never integrate NaN
            self._warn('step', f'step refused: {exc}')
            return False
        self.applied = applied
        if k < len(self._rec):
            self._rec[k] = (k * self.dt, x[0], x[1], x[2], x[3], applied[0], applied[1])
        self.k = k + 1
        if self.k >= self.steps:
            self._finish()
        return True

    def _realtime_tick(self):
        """
        Real time: step dt with the latest valid command (or the watchdog torque), ZOH.

        Sim time follows the steady clock: if this callback comes late by whole periods, the
        missed steps are taken now (same command, counted as late) before the state goes
        out.  More than ``max_catch_up`` missed periods are given up (``dropped_periods``):
        sim time then lags wall time by those.
        """
        if self.done:
            return
        now = time.monotonic()
        behind = int((now - self._rt_start) / self.dt) - self.k
        n = max(1, min(behind, self.max_catch_up))
        if behind > self.max_catch_up:
            self.counters['dropped_periods'] += behind - self.max_catch_up
            self._rt_start += (behind - self.max_catch_up) * self.dt  # give up those
        for i in range(n):
            if self.done:
                break
            on_time = self._fresh and i == 0
            self._fresh = False
            self._realtime_step(now, on_time)
        if not self.done:
            self._publish_state()

    def _realtime_step(self, now, on_time):
        k = self.k
        if self._command_time is None or now - self._command_time > self.watchdog_timeout:
            tau = self.watchdog_torque
            if not self._watchdog_active:
                self._watchdog_active = True
                self.counters['watchdog_trips'] += 1
                self._publish_bool(self.watchdog_pub, True)
                self.get_logger().warning(
                    f'watchdog: no valid command for {self.watchdog_timeout} s, applying the '
                    f'safe torque {self.watchdog_torque} N m')
            self.counters['watchdog_ticks'] += 1
        else:
            tau = self._command
            if self._watchdog_active:
                self._watchdog_active = False
                self._publish_bool(self.watchdog_pub, False)
                self.get_logger().info('watchdog: commands are back')
        if not on_time:
            self.counters['late_ticks'] += 1
        if k < len(self._rt_rec):
            latency = self._first_command_latency if on_time else math.nan
            self._rt_rec[k] = (1.0 if on_time else 0.0, latency,
                               1.0 if self._watchdog_active else 0.0)
        self._advance(tau)

    def _finish(self):
        """End the run: publish the final state, latch ~/done, write the record."""
        self._wall_s = time.perf_counter() - self._wall_start if self._wall_start else 0.0
        self._publish_state()
        self._awaiting = False
        self.done = True
        self._rt_running = False
        if self._rt_timer is not None:
            self._rt_timer.cancel()
        if self.record_file:  # before ~/done: the record exists once the end is announced
            self.write_record(self.record_file)
        self._publish_bool(self.done_pub, True)
        rate = self.k / self._wall_s if self._wall_s > 0 else float('nan')
        self.get_logger().info(
            f'run done: {self.k} ticks in {self._wall_s:.3f} s wall ({rate:.0f} ticks/s), '
            f'counters {self.counters}')
        if self.exit_on_done:
            # Linger 0.3 s so that the latched ~/done reaches the subscribers.
            self._stop_at = time.monotonic() + 0.3

    def write_record(self, path):
        """Write rows 0..k-1 of the run to ``path`` (npz, written atomically)."""
        n = min(self.k, len(self._rec))
        tmp = path + '.tmp.npz'
        np.savez(tmp, rows=self._rec[:n], realtime=self._rt_rec[:n], times=self._times[:n + 1],
                 arrivals=self._arrivals[:self._n_arrivals], dt=self.dt,
                 wall_s=self._wall_s, mode=self.mode, counters=json.dumps(self.counters))
        os.replace(tmp, path)

    # ------------------------------------------------------------------ services
    def _on_reset(self, request, response):
        self._stop_realtime()
        with self._lock:
            self._begin_episode()
            self._started = False  # the housekeeping timer starts the new episode
            self._stop_at = None
        response.success = True
        response.message = (f'reset to position {self.scenario.position} rad, velocity '
                            f'{self.scenario.velocity} rad/s, tick 0')
        self.get_logger().info(response.message)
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
            self.get_logger().info(f'arm_sim stopping at tick {self.k}, counters {self.counters}')


def main(args=None):
    """Run the arm_sim node (``ros2 run nnftsmc_ros arm_sim``)."""
    return run_main(ArmSim, args)


if __name__ == '__main__':
    main()
