"""
The controller node: one of the five core control laws answering every /joint_states.

For each valid state (sample k, stamp k dt) it samples the scenario's reference at
t_k = k dt, calls ``law.compute`` (the same core code as the headless benchmark) and
publishes, in this order:

- ``/effort_controller/commands`` (std_msgs/Float64MultiArray [tau1, tau2], N m);
- ``/reference`` (sensor_msgs/JointState): q_d (rad), dq_d (rad/s), stamp of the state;
- ``~/state`` (std_msgs/Float64MultiArray, layout in :data:`STATE_LAYOUT`, also written in
  the message's ``layout.dim[0].label``).

States with NaN / Inf, wrong sizes or names, or a stamp older than the last answered one
(or older than ``max_state_age`` by the node clock, which follows /clock with
``use_sim_time``) are rejected with a counter and a throttled warning.  The same stamp again
(a lockstep republish) gets the same command again, not a second law step.  A state at
tick 0 starts a new episode: the law is reset.
"""

import json
import math
import os
import time

# First: nodes/common.py defers SIGINT / SIGTERM while the rest imports (slow).
from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, LAW_NAMES, validate_gains
from nnftsmc_ros.control.simulate import build_law
from nnftsmc_ros.names import (COMMANDS_TOPIC, DONE_TOPIC, EXECUTORS, JOINT_NAMES,
                               JOINT_STATES_TOPIC, REFERENCE_TOPIC)
from nnftsmc_ros.ros.messages import dt_to_ns, stamp_to_tick
from nnftsmc_ros.ros.qos import latched_qos, stream_qos
from nnftsmc_ros.ros.runtime import (apply_cpu_affinity, run_main, set_realtime_priority,
                                     wait_for_acks)
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

#: Entries of the ``~/state`` diagnostics vector, in order.  e1 = q - q_d (rad),
#: e2 = dq - dq_d (rad/s), a = DDPG compensation (N m, 0 for the other laws),
#: compensator_version = -1 without a compensator, compute_us = law.compute time (us).
STATE_LAYOUT = ('k', 't', 's1', 's2', 'e1_1', 'e1_2', 'e2_1', 'e2_2', 'a1', 'a2',
                'compensator_version', 'compute_us')
#: Gains whose change rebuilds (and so resets) the law instead of editing it in place.
_STRUCTURAL = {'rbf_smc': ('nodes', 'center_range', 'width')}
#: Parameters that may change at run time besides control_law and the gains.
_RUNTIME = ('publish_reference', 'publish_state', 'max_state_age', 'warn_period')


def _descriptor(text, read_only=False):
    return ParameterDescriptor(description=text, read_only=read_only)


class Controller(Node):
    """Answer each /joint_states with one torque command computed by a core control law."""

    NODE_NAME = 'controller'

    def __init__(self, **kwargs):
        """Declare the parameters, build the law and wire the topics."""
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.declare_parameter
        p('scenario_file', '', _descriptor(
            'scenario YAML (reference, dt, nominal model); empty: paper_default', True))
        p('control_law', 'nnftsmc', _descriptor(' | '.join(LAW_NAMES)))
        for law, gains in DEFAULT_GAINS.items():
            for key, value in gains.items():
                p(f'{law}.{key}', value, _descriptor(f'{law} gain {key}'))
        p('checkpoint', '', _descriptor(
            'ddpg_nnftsmc compensator checkpoint (npz); empty: no compensator, a = 0'))
        p('learn_online', False, _descriptor(
            'ddpg_nnftsmc: send transitions to the trainer and take its weights '
            '(nodes/live_link.py); needs a checkpoint', True))
        p('transitions_every', 100, _descriptor('learn_online: ticks per transition batch',
                                                True))
        p('exploration_sigma', 0.05, _descriptor(
            'learn_online: exploration noise std (normalised action, eq. 27)', True))
        p('max_state_age', 0.0, _descriptor(
            'reject states older than this by the node clock, s; 0: no age check'))
        p('publish_reference', True, _descriptor('publish /reference'))
        p('publish_state', True, _descriptor('publish ~/state diagnostics'))
        p('qos_depth', 1, _descriptor('history depth of the loop topics', True))
        p('publisher_depth', 0, _descriptor(
            'history depth of the publishers (commands, /reference, ~/state; a slow reader such '
            'as a recorder loses what falls out of it); 0: qos_depth', True))
        p('done_topic', DONE_TOPIC, _descriptor('latched end-of-run flag to follow', True))
        p('record_file', '', _descriptor('write the episode (npz) here when the run ends', True))
        p('exit_on_done', False, _descriptor('stop the node once the run has ended', True))
        p('warn_period', 1.0, _descriptor('minimum time between two warnings of a kind, s'))
        p('executor', 'events', _descriptor('events | single', True))
        p('reuse_messages', True, _descriptor(
            'fill one preallocated message per topic (false: new messages per tick)', True))
        p('realtime_priority', 0, _descriptor(
            'SCHED_FIFO priority 1-99 of all threads (needs CAP_SYS_NICE / root; falls back '
            'to nice -10, then nothing, with a warning); 0: normal scheduling', True))
        affinity = _descriptor('CPUs this process may run on (os.sched_setaffinity), e.g. [1]; '
                               'empty: all', True)
        affinity.dynamic_typing = True
        p('cpu_affinity', [], affinity)
        p('gc_disable', False, _descriptor(
            'turn the garbage collector off while running (a young-generation collection '
            'every second instead)', True))
        gp = self.get_parameter
        self.reuse_messages = bool(gp('reuse_messages').value)
        apply_cpu_affinity(self, gp('cpu_affinity').value)
        if int(gp('realtime_priority').value) > 0:
            set_realtime_priority(self, int(gp('realtime_priority').value))
        if gp('executor').value not in EXECUTORS:
            raise ValueError(f'executor must be one of {EXECUTORS}, got {gp("executor").value!r}')
        path = gp('scenario_file').value or default_scenario_path()
        self.scenario = load_scenario(path)
        self.dt = self.scenario.dt
        self.dt_ns = dt_to_ns(self.dt)
        self._sample = self.scenario.reference.sample
        self.gains = {}
        for law in DEFAULT_GAINS:
            given = {key: gp(f'{law}.{key}').value for key in DEFAULT_GAINS[law]}
            self.gains[law] = validate_gains(law, given)
        self.law_name = gp('control_law').value
        if self.law_name not in LAW_NAMES:  # at start: refuse to run (at run time: refused)
            raise ValueError(f'control_law {self.law_name!r} is not one of '
                             f'{", ".join(LAW_NAMES)}')
        self.compensator = None
        self.compensator_version = None  # None: ask the compensator (its ``version``)
        self._pending_compensator = None
        self.link = None
        if gp('checkpoint').value:
            self.compensator = self._load_checkpoint(gp('checkpoint').value)
        if gp('learn_online').value:
            if self.compensator is None:
                raise ValueError('learn_online needs a checkpoint (the actor to start from)')
            from nnftsmc_ros.ros.live_link import LiveLink
            self.link = LiveLink(self, self.compensator, gp('transitions_every').value,
                                 gp('exploration_sigma').value)
            self.compensator = self.link.law_compensator  # records a transition per tick
        self.law = self._build(self.law_name, self.gains[self.law_name])
        self.max_state_age = float(gp('max_state_age').value)
        self.publish_reference = bool(gp('publish_reference').value)
        self.publish_state = bool(gp('publish_state').value)
        self.warn_period = float(gp('warn_period').value)
        self.record_file = gp('record_file').value
        self.exit_on_done = bool(gp('exit_on_done').value)
        self.stop_requested = False
        self.add_on_set_parameters_callback(self._on_set_parameters)

        depth = gp('qos_depth').value
        pub_depth = gp('publisher_depth').value or depth
        self.command_pub = None  # learn_online: only once the trainer's weights passed the
        if self.link is not None:  # gate, so that arm_sim's start gate holds until then
            self.link.on_ready(lambda: self._make_command_pub(pub_depth))
        else:
            self._make_command_pub(pub_depth)
        self.reference_pub = self.create_publisher(JointState, REFERENCE_TOPIC,
                                                   stream_qos(pub_depth))
        self.state_pub = self.create_publisher(Float64MultiArray, '~/state',
                                               stream_qos(pub_depth))
        self.state_sub = self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state,
                                                  stream_qos(depth))
        self.done_sub = self.create_subscription(Bool, gp('done_topic').value, self._on_done,
                                                 latched_qos())
        self.reset_srv = self.create_service(Trigger, '~/reset', self._on_reset)

        self._make_messages()
        self.counters = {'states': 0, 'commands': 0, 'rejected_size': 0, 'rejected_names': 0,
                         'rejected_nonfinite': 0, 'rejected_stale': 0, 'repeated': 0,
                         'nonfinite_torque': 0, 'episodes': 0, 'waiting_weights': 0}
        self._last_warn = {}
        self._last_k = None
        self._last_command = None
        self._record_written = False
        self._new_record(self.scenario.steps + 1)
        self.get_logger().info(
            f'controller: law {self.law_name}, scenario {self.scenario.name!r} ({path}), '
            f'dt {self.dt} s')

    # ------------------------------------------------------------------ law management
    def _build(self, name, gains):
        """Return a fresh law ``name`` with ``gains`` (the compensator for ddpg_nnftsmc)."""
        comp = self.compensator if name == 'ddpg_nnftsmc' else None
        return build_law(self.scenario, name, gains, comp)

    def _load_checkpoint(self, path):
        """Return the compensator stored in checkpoint ``path`` (raises ValueError, OSError)."""
        from nnftsmc_ros.learning.compensator import load_compensator
        from nnftsmc_ros.arm.dynamics import NominalModel
        nominal = NominalModel.from_params(self.scenario.params, self.scenario.model_error)
        return load_compensator(path, nominal, self.dt)

    def set_compensator(self, compensator, version=None):
        """
        Swap the DDPG-NNFTSMC compensator between two ticks.

        ``compensator`` is any object with ``reset()`` and ``__call__(signals) -> (2,)``
        (see :class:`nnftsmc_ros.control.controllers.DDPGNNFTSMC`), or None for a = 0.
        ``version`` (a number, e.g. the trainer's update count) is reported on ``~/state``.
        Safe to call from another thread: the swap happens at the start of the next tick.
        """
        self._pending_compensator = (compensator, None if version is None else float(version))

    def _version(self):
        """Return the version of the compensator in use (-1 without one)."""
        if self.link is not None:
            return float(self.link.version)
        if self.compensator_version is not None:
            return self.compensator_version
        return float(getattr(self.compensator, 'version', -1))

    def _apply_pending_compensator(self):
        pending, self._pending_compensator = self._pending_compensator, None
        self.compensator, self.compensator_version = pending
        if self.law_name == 'ddpg_nnftsmc':
            self.law.set_compensator(self.compensator)

    def _on_set_parameters(self, params):
        """Validate run-time changes; on any bad value refuse all of them, law untouched."""
        law_name = self.law_name
        touched = {}
        runtime = {}
        compensator = None
        for param in params:
            name, value = param.name, param.value
            if name == 'checkpoint':
                try:
                    compensator = (self._load_checkpoint(value) if value else False)
                except (OSError, ValueError) as exc:
                    return SetParametersResult(
                        successful=False, reason=f'checkpoint {value!r} refused: {exc}')
            elif name == 'control_law':
                if value not in LAW_NAMES:
                    return SetParametersResult(
                        successful=False,
                        reason=f'control_law {value!r} is not one of {", ".join(LAW_NAMES)}')
                law_name = value
            elif '.' in name and name.split('.', 1)[0] in DEFAULT_GAINS:
                law, key = name.split('.', 1)
                touched.setdefault(law, {})[key] = value
            elif name == 'max_state_age':
                if not (math.isfinite(value) and value >= 0.0):
                    return SetParametersResult(
                        successful=False, reason=f'max_state_age must be >= 0, got {value!r}')
                runtime[name] = float(value)
            elif name == 'warn_period':
                if not (math.isfinite(value) and value >= 0.0):
                    return SetParametersResult(
                        successful=False, reason=f'warn_period must be >= 0, got {value!r}')
                runtime[name] = float(value)
            elif name in _RUNTIME:
                runtime[name] = value
        new_gains = {}
        try:
            for law, changes in touched.items():
                new_gains[law] = validate_gains(law, dict(self.gains[law], **changes))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        gains = dict(self.gains, **new_gains)
        rebuild = law_name != self.law_name or any(
            key in touched.get(law_name, {}) for key in _STRUCTURAL.get(law_name, ()))
        new_law = None
        if rebuild:
            try:
                new_law = self._build(law_name, gains[law_name])
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        # Everything is valid: commit (between two ticks: callbacks never overlap).
        self.gains = gains
        if new_law is not None:
            self.law, self.law_name = new_law, law_name
            self.get_logger().info(f'control law now {law_name} (fresh state)')
        elif law_name in new_gains:
            self.law.gains = gains[law_name]
            self.get_logger().info(f'{law_name} gains now {gains[law_name]}')
        for name, value in runtime.items():
            setattr(self, name, value)
        if compensator is not None:
            comp = compensator or None
            self.set_compensator(comp, getattr(comp, 'version', None))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ helpers
    def _make_command_pub(self, depth):
        self.command_pub = self.create_publisher(Float64MultiArray, COMMANDS_TOPIC,
                                                 stream_qos(depth))

    def _make_messages(self):
        """Allocate the outgoing messages (once, or per tick without reuse_messages)."""
        self._command_msg = Float64MultiArray()
        self._command_msg.data = [0.0, 0.0]
        self._reference_msg = JointState()
        self._reference_msg.name = list(JOINT_NAMES)
        self._reference_msg.position = [0.0, 0.0]
        self._reference_msg.velocity = [0.0, 0.0]
        self._diag_msg = Float64MultiArray()
        self._diag_msg.layout.dim = [MultiArrayDimension(
            label=','.join(STATE_LAYOUT), size=len(STATE_LAYOUT), stride=len(STATE_LAYOUT))]
        self._diag_msg.data = [0.0] * len(STATE_LAYOUT)

    def _warn(self, kind, text):
        now = time.monotonic()
        if now - self._last_warn.get(kind, -math.inf) >= self.warn_period:
            self._last_warn[kind] = now
            self.get_logger().warning(f'{text} (counters: {self.counters})')

    def _new_record(self, n):
        # qd1, qd2, dqd1, dqd2, s1, s2, tau1, tau2, compute_ns, sent (time.monotonic after
        # publishing the command, s) per tick k.
        self._rec = np.full((n, 10), np.nan)
        self._rec_n = 0

    def _record(self, k, row):
        if k >= len(self._rec):
            grown = np.full((max(2 * len(self._rec), k + 1), 10), np.nan)
            grown[:len(self._rec)] = self._rec
            self._rec = grown
        self._rec[k] = row
        if k + 1 > self._rec_n:
            self._rec_n = k + 1

    def _reject(self, counter, text):
        self.counters[counter] += 1
        self._warn(counter, text)

    # ------------------------------------------------------------------ the tick
    def _on_state(self, msg):
        """Validate a state, compute the torque, publish command, reference and diagnostics."""
        self.counters['states'] += 1
        pos, vel = msg.position, msg.velocity
        if len(pos) != 2 or len(vel) != 2:
            return self._reject('rejected_size', f'rejected a state with {len(pos)} positions '
                                f'and {len(vel)} velocities (expected 2 and 2)')
        names = msg.name
        if len(names) != 2:
            return self._reject('rejected_names', f'rejected a state naming {list(names)}')
        if names[0] == JOINT_NAMES[0] and names[1] == JOINT_NAMES[1]:
            q, dq = (pos[0], pos[1]), (vel[0], vel[1])
        elif names[0] == JOINT_NAMES[1] and names[1] == JOINT_NAMES[0]:
            q, dq = (pos[1], pos[0]), (vel[1], vel[0])
        else:
            return self._reject('rejected_names', f'rejected a state naming {list(names)} '
                                f'(expected {list(JOINT_NAMES)})')
        if not (math.isfinite(q[0]) and math.isfinite(q[1]) and math.isfinite(dq[0])
                and math.isfinite(dq[1])):
            return self._reject('rejected_nonfinite', f'rejected a non-finite state {q}, {dq}')
        if self.link is not None and not self.link.ready():  # learn_online: trainer's weights
            return self._reject('waiting_weights', 'no authenticated weights yet: not answered')
        stamp = msg.header.stamp
        k = stamp_to_tick(stamp, self.dt_ns)
        last = self._last_k
        if last is not None and k == last and self._last_command is not None:
            self.counters['repeated'] += 1
            self._publish_command(*self._last_command)
            return None
        if k == 0:
            self._start_episode()
        elif last is not None and k < last:
            return self._reject('rejected_stale', f'rejected a stale state: tick {k} after '
                                f'tick {last}')
        if self.max_state_age > 0.0:
            age = (self.get_clock().now().nanoseconds
                   - (stamp.sec * 1_000_000_000 + stamp.nanosec)) * 1e-9
            if age > self.max_state_age:
                return self._reject('rejected_stale', f'rejected a state {age:.3f} s old '
                                    f'(max_state_age {self.max_state_age} s)')
        if self._pending_compensator is not None:
            self._apply_pending_compensator()
        if not self.reuse_messages:
            self._make_messages()
        t = k * self.dt
        qd, dqd, ddqd = self._sample(t)
        law = self.law
        c0 = time.perf_counter_ns()
        tau1, tau2 = law.compute(t, q, dq, qd, dqd, ddqd)
        compute_ns = time.perf_counter_ns() - c0
        if self.link is not None:
            self.link.after_tick()
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            self._last_k = k
            self._last_command = None
            return self._reject('nonfinite_torque', f'{self.law_name} gave a non-finite '
                                f'torque ({tau1}, {tau2}) at t = {t}: not sent')
        self._publish_command(tau1, tau2)
        sent = time.monotonic()
        self._last_k = k
        self._last_command = (tau1, tau2)
        s = law.s
        if self.publish_reference:
            ref = self._reference_msg
            ref.header.stamp = stamp
            ref.position[0], ref.position[1] = qd
            ref.velocity[0], ref.velocity[1] = dqd
            self.reference_pub.publish(ref)
        if self.publish_state:
            a = getattr(law, 'compensation', (0.0, 0.0))
            d = self._diag_msg.data
            d[0], d[1], d[2], d[3] = k, t, s[0], s[1]
            d[4], d[5] = q[0] - qd[0], q[1] - qd[1]
            d[6], d[7] = dq[0] - dqd[0], dq[1] - dqd[1]
            d[8], d[9] = a
            d[10] = self._version() if self.law_name == 'ddpg_nnftsmc' else -1.0
            d[11] = compute_ns * 1e-3
            self.state_pub.publish(self._diag_msg)
        self._record(k, (qd[0], qd[1], dqd[0], dqd[1], s[0], s[1], tau1, tau2, compute_ns,
                         sent))
        return None

    def _publish_command(self, tau1, tau2):
        data = self._command_msg.data
        data[0], data[1] = tau1, tau2
        self.command_pub.publish(self._command_msg)
        self.counters['commands'] += 1

    def _start_episode(self):
        """Tick 0: reset the law (as the headless loop does) and the record."""
        self.law.reset()
        self._last_k = None
        self._last_command = None
        self.counters['episodes'] += 1
        self._record_written = False
        self._rec_n = 0
        self._rec[:] = np.nan

    # ------------------------------------------------------------------ end of run, reset
    def _on_done(self, msg):
        if not msg.data:
            return
        self.get_logger().info(f'run done: {self._rec_n} ticks answered, counters '
                               f'{self.counters}')
        if self.record_file:
            self.write_record(self.record_file)
            self._record_written = True
        if self.exit_on_done:
            self.stop_requested = True

    def write_record(self, path):
        """Write the episode's rows 0..n-1 to ``path`` (npz, written atomically)."""
        tmp = path + '.tmp.npz'
        np.savez(tmp, rows=self._rec[:self._rec_n], dt=self.dt, law=self.law_name,
                 counters=json.dumps(self.counters))
        os.replace(tmp, path)

    def _on_reset(self, request, response):
        self._start_episode()
        response.success = True
        response.message = f'{self.law_name} reset'
        return response

    def on_exit(self):
        """Write the record if the end of the run was missed; log the counters."""
        if self.record_file and not self._record_written and self._rec_n:
            self.write_record(self.record_file)
        if self.context.ok():
            wait_for_acks([p for p in (self.command_pub, self.reference_pub, self.state_pub) if p])
            self.get_logger().info(f'controller stopping, counters {self.counters}')


def main(args=None):
    """Run the controller node (``ros2 run nnftsmc_ros controller``)."""
    return run_main(Controller, args)


if __name__ == '__main__':
    main()
