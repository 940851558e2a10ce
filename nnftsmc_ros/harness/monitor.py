"""
Watch a running graph from a tool: each episode's errors, and the ``~/reset`` services.

:class:`EpisodeErrors` (no rclpy) collects the controller's ``/controller/state`` rows
(``k, t, s1, s2, e1_1, e1_2, e2_1, e2_2, a1, a2, version, compute_us`` on the paper arm;
``control.step.state_layout(n)``: 4 + 4 n values on an arm of n joints) of one episode and
returns eq. 34's RMS errors per joint: E_s over e1 = q - q_d (rad), E_v over e2 = dq - dq_d
(rad/s), and the mean |a| of the learned compensation (N m).  :class:`GraphMonitor` is the
rclpy side bringup uses: a node in a context of its own (no signal handlers, so the tool keeps
its own Ctrl-C), spinning in a thread, that calls back when an episode has ended and can reset
arm_sim and the controller for the next episode.  Like the controller, it takes the latched
``/arm_sim/done`` (anyone on the domain may publish it) only at the scenario's end time, from
the simulator's own stamps: once it has seen a ``/joint_states`` of tick >= the scenario's
steps in the current episode (the controller's tick timeline,
:class:`nnftsmc_ros.control.state_check.Timeline`, with a new episode at tick 0);
an earlier ``true`` waits for that tick (:class:`nnftsmc_ros.control.end_of_run.EndOfRun`,
doc/threat_model.md).  It subscribes to
``/arm_sim/done`` only once its ``/controller/state`` subscription has matched the
controller's publisher, so that arm_sim's start gate ``/arm_sim/done@<monitor>`` holds tick 0
until the monitor can see every row.  Its readers hold a whole episode (:func:`queue_depth`)
and its callbacks take every waiting message (:mod:`nnftsmc_ros.ros.drain`), so a monitor
slower than the graph reports late, not from fewer ticks (a composed lockstep graph ran at
1,300 ticks/s, and a reader of depth 1,000 reported from 6,722 of 10,000).
:class:`NodeThread` is the node, context, executor and spin thread alone, for every tool that
watches a graph from its own process (GraphMonitor, fault_campaign's Monitor,
:func:`wait_for_latched`).
"""

import threading
import time
from typing import Callable, Dict, Optional

from nnftsmc_ros.control.end_of_run import EARLY, END, EndOfRun, QUIET_S
from nnftsmc_ros.control.metrics import rms
from nnftsmc_ros.control.state_check import (EPISODE, MAX_JUMP_S, max_tick, Rejected, REPEAT,
                                             Timeline)
from nnftsmc_ros.names import (ARM_SIM_NODE, CONTROLLER_NODE, CONTROLLER_STATE_TOPIC,
                               DONE_TOPIC, JOINT_STATES_TOPIC)
import numpy as np


#: Most messages a monitor's reader holds (an episode of 200 s at 1 kHz; 1,000 before).
MAX_QUEUE = 200_000


def queue_depth(steps: Optional[int]) -> int:
    """Return the monitor's reader depth: an episode's ticks and its final state, capped."""
    return min(MAX_QUEUE, max(1000, int(steps or 0) + 10))


class EpisodeErrors:
    """The e1, e2 and a of one episode's ticks, by tick k (a repeated k counts once)."""

    def __init__(self, steps: Optional[int] = None):
        """Start empty; ``steps``: ticks of an episode (later ones, the final state, left out)."""
        self.steps = steps
        self.rows: Dict[int, np.ndarray] = {}

    def add(self, data) -> None:
        """Add one ``/controller/state`` row; a row with k = 0 starts a new episode."""
        data = np.asarray(data, dtype=float)
        n = (data.shape[0] - 4) // 4  # joints: 4 + 4 n values
        if n < 1 or data.shape[0] != 4 + 4 * n or not np.isfinite(data[0]):
            return
        k = int(data[0])
        if k == 0 or (self.rows and len(next(iter(self.rows.values()))) != 3 * n):
            self.rows.clear()
        if self.steps is not None and k >= self.steps:
            return
        self.rows[k] = data[2 + n:2 + 4 * n].copy()  # e1, e2, a: n each

    def summary(self) -> Optional[dict]:
        """Return ``{'ticks', 'steps', 'rms_position', 'rms_velocity', 'mean_abs_a'}`` or None."""
        if not self.rows:
            return None
        table = np.array([self.rows[k] for k in sorted(self.rows)])
        n = table.shape[1] // 3
        return {'ticks': int(table.shape[0]), 'steps': self.steps,
                'rms_position': rms(table[:, 0:n]).tolist(),
                'rms_velocity': rms(table[:, n:2 * n]).tolist(),
                'mean_abs_a': np.mean(np.abs(table[:, 2 * n:3 * n]), axis=0).tolist()}


def format_summary(summary: Optional[dict]) -> str:
    """Return e.g. ``E_s = 0.0044 / 0.0039 rad, E_v = ... rad/s, |a| mean ... N m``."""
    if summary is None:
        return 'no /controller/state received (publish_state off?): errors unknown'
    es, ev, a = summary['rms_position'], summary['rms_velocity'], summary['mean_abs_a']
    ticks = f'{summary["ticks"]} ticks'
    if summary.get('steps') and summary['ticks'] < summary['steps']:
        ticks = f'only {summary["ticks"]} of {summary["steps"]} ticks received'
    joints = ' / '.join(str(j + 1) for j in range(len(es)))
    return (f'E_s = {" / ".join(f"{v:.4f}" for v in es)} rad, '
            f'E_v = {" / ".join(f"{v:.4f}" for v in ev)} rad/s '
            f'(joint {joints}, eq. 34, {ticks}), '
            f'mean |a| = {" / ".join(f"{v:.2f}" for v in a)} N m')


class NodeThread:
    """
    An rclpy node in a context of its own, spun by a daemon thread: a tool's eyes on a graph.

    ``node`` is created at once: add subscriptions, timers and clients to it, then
    :meth:`start`.  No rclpy signal handlers: the tool keeps its own Ctrl-C.  The thread
    calls ``spin_once`` (0.1 s) until :meth:`close` or the context's shutdown; an exception
    out of it (the context shut down under the executor) ends it quietly.
    """

    def __init__(self, name: str, thread_name: Optional[str] = None):
        """Init the context and create the node ``name`` (not spun yet)."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        # args=[]: not the tool's sys.argv, whose --param node:name:=value rcl would read as
        # a deprecated remap rule (a WARN at every start).
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            self.node = rclpy.create_node(name, context=self.context)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise
        self.executor = SingleThreadedExecutor(context=self.context)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=thread_name or name,
                                        daemon=True)

    def start(self) -> 'NodeThread':
        """Start spinning the node in the thread; return self."""
        self.executor.add_node(self.node)
        self._thread.start()
        return self

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: B902 - the context was shut down under the executor
                break

    def close(self, timeout: float = 2.0):
        """Stop spinning, destroy the node and shut the context down."""
        self._stop.set()
        try:
            self.executor.shutdown(timeout_sec=1.0)
            if self._thread.is_alive():
                self._thread.join(timeout=timeout)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)


class GraphMonitor:
    """
    An rclpy node in its own context that reports episode ends and resets episodes.

    ``on_done(summary)`` is called from the spin thread when the episode has ended (a
    ``/arm_sim/done`` true taken at the end tick, see the module text) and its rows are in
    (all ``steps`` of them, or none came for SETTLE s).  :attr:`early_at` holds, per early
    ``done`` message, the last tick taken when it came, :attr:`rejected_states` counts the
    ``/joint_states`` off the timeline.
    """

    #: s without a new row after the end of an episode before it is reported as it is.
    SETTLE = 0.5
    #: The topic the monitor subscribes to once it is ready (arm_sim's gate: READY_TOPIC@node).
    READY_TOPIC = DONE_TOPIC

    def __init__(self, on_done: Callable[[Optional[dict]], None], steps: int, dt: float,
                 name: str = 'bringup_monitor', wait_for_state: bool = True):
        """
        Create the context and node and start spinning.

        ``steps``: the scenario's ticks (duration / dt; the end tick, and see EpisodeErrors);
        ``dt``: its period (s), which turns the stamps into ticks; ``wait_for_state``:
        subscribe to ``~/done`` only once ``/controller/state`` is matched (False: at once,
        for a controller that does not publish its state).
        """
        from nnftsmc_ros.ros.drain import drain
        from nnftsmc_ros.ros.messages import dt_to_ns, stamp_to_tick
        from nnftsmc_ros.ros.qos import latched_qos, stream_qos
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64MultiArray
        from std_srvs.srv import Trigger

        self._on_done, self._drain = on_done, drain
        self.errors = EpisodeErrors(steps)
        self._lock = threading.Lock()
        self._spinner = NodeThread(name, thread_name='bringup-monitor')
        self.context, self.node = self._spinner.context, self._spinner.node
        # Readers that hold a whole episode: a monitor slower than the graph (a composed
        # lockstep graph at 1,300 ticks/s) reports late, not from fewer ticks.
        depth = queue_depth(steps)
        self._state_sub = self.node.create_subscription(
            Float64MultiArray, CONTROLLER_STATE_TOPIC, self._on_state, stream_qos(depth))
        self.end_of_run = EndOfRun(steps)
        self.early_at = []  # per early done: the last tick taken then (None: none yet)
        self.rejected_states = 0
        self._tick_of = lambda stamp, dt_ns=dt_to_ns(dt): stamp_to_tick(stamp, dt_ns)
        self._timeline = Timeline(max_tick(steps), int(round(MAX_JUMP_S / dt)))
        self._episode = 0  # +1 at each new episode of arm_sim's stamps
        self._joint_state_sub = self.node.create_subscription(
            JointState, JOINT_STATES_TOPIC, self._on_joint_states, stream_qos(depth))
        # Ready (READY_TOPIC@<name> in arm_sim's start gate) only once the controller's
        # ~/state publisher is matched: the latched ~/done is subscribed to then.
        self._done_sub = None
        self._done_args = (Bool, DONE_TOPIC, self._on_done_msg, latched_qos())
        if not wait_for_state:
            self._done_sub = self.node.create_subscription(*self._done_args)
        self._clients = [self.node.create_client(Trigger, f'/{node}/reset')
                         for node in (CONTROLLER_NODE, ARM_SIM_NODE)]
        self._trigger = Trigger
        self._done_at = None
        self._last_row = 0.0
        self._last_joint_state = time.monotonic()
        self.node.create_timer(0.05, self._on_timer)
        self.executor = self._spinner.start().executor

    def _on_state(self, msg):
        """Take this row and every other one waiting (ros/drain.py: one per executor cycle)."""
        with self._lock:
            self._add_row(msg)
            self._drain(self._state_sub, self._add_row)
            self._last_row = time.monotonic()

    def _add_row(self, msg):
        self.errors.add(msg.data)

    def _on_joint_states(self, msg):
        """Follow this and every other waiting state (see _on_joint_state)."""
        self._on_joint_state(msg)
        self._drain(self._joint_state_sub, self._on_joint_state)

    def _on_joint_state(self, msg):
        """Follow arm_sim's stamps: the tick timeline, new episodes, the end tick."""
        self._last_joint_state = time.monotonic()
        k = self._tick_of(msg.header.stamp)
        try:
            decision = self._timeline.classify(k, True)
        except Rejected:
            self.rejected_states += 1
            return
        if decision == REPEAT:
            return
        last = self._timeline.last_k
        if decision == EPISODE or (last is not None and k < last):
            self._episode += 1
            self._timeline.reset()
        self._timeline.accept(k)
        if self.end_of_run.tick(k, self._episode):
            self._ended()

    def _on_done_msg(self, msg):
        said = self.end_of_run.done(bool(msg.data), self._episode)
        if said == END:
            self._ended()
        elif said == EARLY:
            self.early_at.append(self._timeline.last_k)

    def _ended(self):
        # The rows still queued on the other topic come first (see _on_timer).
        self._done_at = time.monotonic()

    def _on_timer(self):
        """Get ready; report an ended episode once its rows are in (all, or none for SETTLE s)."""
        if self._done_sub is None:
            if self._state_sub.get_publisher_count() >= 1:
                self._done_sub = self.node.create_subscription(*self._done_args)
            return
        if self._done_at is None:
            # A monitor that missed the end tick (a slow subscriber under load): a waiting
            # done ends the episode it has taken states of once arm_sim has been quiet for
            # QUIET_S (an episode already ended, or none begun, is not ended again).
            if self._timeline.last_k is not None and \
                    time.monotonic() - self._last_joint_state > QUIET_S and \
                    self.end_of_run.silence(self._episode):
                self._ended()
            return
        with self._lock:
            complete = self.errors.steps is not None and len(self.errors.rows) >= \
                self.errors.steps
            quiet = time.monotonic() - max(self._done_at, self._last_row) > self.SETTLE
            if not (complete or quiet):
                return
            summary = self.errors.summary()
            self._done_at = None
        self._on_done(summary)

    def reset(self, timeout: float = 5.0) -> bool:
        """Call ``/controller/reset``, then ``/arm_sim/reset``; return whether both answered."""
        ok = True
        for client in self._clients:
            if not client.wait_for_service(timeout_sec=timeout):
                ok = False
                continue
            future = client.call_async(self._trigger.Request())
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            ok = done.wait(timeout) and future.result() is not None \
                and bool(future.result().success) and ok
        return ok

    def close(self):
        """Stop spinning and shut the context down."""
        self._spinner.close()


def wait_for_latched(topic: str, msg_type, timeout: float,
                     alive: Optional[Callable[[], bool]] = None) -> bool:
    """
    Wait up to ``timeout`` s for a latched (transient local) message on ``topic``.

    In an rclpy context of its own (no signal handlers); ``alive()`` false stops the wait
    (e.g. the publishing process died).  Returns whether a message came.
    """
    from nnftsmc_ros.ros.qos import latched_qos

    watcher = NodeThread('nnftsmc_wait')  # spun here, in the caller's thread
    got = []
    try:
        watcher.node.create_subscription(msg_type, topic, got.append, latched_qos())
        watcher.executor.add_node(watcher.node)
        end = time.monotonic() + timeout
        while not got and time.monotonic() < end and (alive is None or alive()):
            watcher.executor.spin_once(timeout_sec=0.1)
    finally:
        watcher.close()
    return bool(got)
