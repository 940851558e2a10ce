"""
The composed graph: arm_sim, controller and optionally the recorder in one process.

The rclpy equivalent of a ROS 2 component container: the nodes are separate ``Node``
objects in one process, one context and one executor, with the same names, topics, QoS,
parameters and bags as the graph of separate processes::

    composed --ros-args --params-file config/arm_sim.yaml --params-file config/controller.yaml
    composed --ros-args -p arm_sim:mode:=realtime -p controller:control_law:=tsmc
    composed --record --ros-args -p recorder:output:=runs/bag   # + the recorder, in-process

Parameters reach each node as they would with separate processes: a params file's
``arm_sim:`` / ``controller:`` / ``recorder:`` sections go to that node, ``/**`` and a bare
``-p name:=value`` to every node, ``-p node:name:=value`` to one node (rcl's node-prefixed
rules; remaps likewise, e.g. ``-r recorder:__node:=my_recorder``).  The executor is
arm_sim's ``executor`` parameter (the controller's is only checked against it).  The real-time
levers act on the whole process: ``realtime_priority`` (the highest of the two nodes) and
``gc_disable`` (either node); ``cpu_affinity`` pins the process to the union of both nodes'
lists.  The trainer stays a separate process (training must never share the control loop's
core).

Delivery between the nodes of the process is intra-process by default
(:mod:`nnftsmc_ros.ros.intra_process`: zero copy, no middleware on the loop's path; other
processes still get every topic over DDS); ``--no-intra-process`` sends it through DDS as
between processes.  For real time the single loop is ``-p arm_sim:realtime_loop:=timer``:
arm_sim's period timer, the controller's law and the command all run in the one executor
thread, in order (read -> update -> write, as ros2_control's controller_manager does), with
``-p arm_sim:realtime_priority:=50`` (SCHED_FIFO for the whole process) and
``-p arm_sim:gc_disable:=true``.

The program stops on SIGINT / SIGTERM, on shutdown, or once every node that has
``exit_on_done`` set has asked to stop (arm_sim 0.3 s after the end of the run, the
controller when it saw ``~/done``); then the nodes are stopped in order (``on_exit``,
destroy; the recorder finalises its bag) and it exits 0.  A node that cannot start (a bad
parameter) logs the reason and the program exits 1.

This is a container program, so it imports the node classes: the one allowed exception to
"nothing imports a node module except tests".
"""

import argparse
import faulthandler
import gc
import os
import signal
import sys
import threading
import time

from nnftsmc_ros.ros.stop import _on_stop_signal, _STOP, STOP_SIGNALS

# Before the slow imports below: a Ctrl-C while rclpy, numpy and the nodes still load makes
# the program exit 0 once main() runs (the console script, or ``python -m`` of this module).
if (threading.current_thread() is threading.main_thread() and sys.argv
        and os.path.basename(sys.argv[0]) in ('composed', 'composed.py')):
    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, _on_stop_signal)

from nnftsmc_ros.bags import BagError  # noqa: E402, I100 - after the signal handlers
from nnftsmc_ros.nodes.arm_sim import ArmSim  # noqa: E402
from nnftsmc_ros.nodes.controller import Controller  # noqa: E402
from nnftsmc_ros.nodes.recorder import Recorder  # noqa: E402
from nnftsmc_ros.ros.intra_process import ignore_local_endpoints, IntraProcess  # noqa: E402
from nnftsmc_ros.ros.runtime import (bad_command_line, guard_parameters,  # noqa: E402
                                     init_rclpy, make_executor, shutdown_executor,
                                     start_error, STOP_DUMP_AFTER)
import rclpy  # noqa: E402
from rclpy.exceptions import ParameterException  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.utilities import remove_ros_args  # noqa: E402

NODE_NAME = 'composed'
#: s; with messages from another thread, the longest wait for them before the executor's own
#: events are looked at again.
CROSS_THREAD_POLL = 0.001


def parse_args(argv):
    """Return the container's own options (``--record``) from ``argv`` (ROS args removed)."""
    parser = argparse.ArgumentParser(
        prog=NODE_NAME, description='arm_sim, controller (and the recorder) in one process')
    parser.add_argument('--record', action='store_true',
                        help='also run the recorder node in this process')
    parser.add_argument('--no-intra-process', dest='intra_process', action='store_false',
                        help='deliver between the nodes of this process over DDS too '
                        '(default: intra-process, nnftsmc_ros.ros.intra_process)')
    return parser.parse_args(remove_ros_args(argv)[1:])


def make_nodes(record, context=None, on_made=None):
    """
    Return the nodes of the graph in start order: recorder (if asked), controller, arm_sim.

    The recorder first, so that it is subscribed before anything is published; arm_sim last,
    so that its controller is already there.  Raises what a constructor raises (ValueError,
    KeyError, OSError, BagError); the nodes already made are destroyed first.
    """
    classes = ([Recorder] if record else []) + [Controller, ArmSim]
    nodes = []
    try:
        for cls in classes:
            nodes.append(guard_parameters(cls(context=context) if context is not None
                                          else cls()))
            if on_made is not None:
                on_made(nodes[-1])
    except BaseException:
        for node in reversed(nodes):
            _destroy(node)
        raise
    return nodes


def _parameter(node, name, default=None):
    return node.get_parameter(name).value if node.has_parameter(name) else default


def apply_process_levers(nodes, log):
    """
    Apply the real-time levers of the nodes to the whole process; return what was applied.

    The nodes already applied their own ``cpu_affinity`` and ``realtime_priority`` to the
    threads that existed when each was made; here they are applied again, once, to every
    thread of the process: the union of the CPU lists and the highest priority.
    """
    from nnftsmc_ros.ros.runtime import apply_cpu_affinity, set_realtime_priority
    cpus = sorted({int(c) for node in nodes for c in (_parameter(node, 'cpu_affinity') or [])
                   if str(c).strip() != ''})
    priority = max(int(_parameter(node, 'realtime_priority', 0) or 0) for node in nodes)
    applied = {}
    if cpus:
        applied['cpus'] = apply_cpu_affinity(log, cpus) and cpus
    if priority > 0:
        applied['priority'] = set_realtime_priority(log, priority)
    return applied


def _destroy(node):
    try:
        node.destroy_node()
    except Exception:  # noqa: B902 - best effort while shutting down
        pass


def should_stop(nodes):
    """Return whether every node with ``exit_on_done`` asked to stop (and there is one)."""
    waiting = [n for n in nodes if _parameter(n, 'exit_on_done', False)]
    return bool(waiting) and all(getattr(n, 'stop_requested', False) for n in waiting)


def spin_nodes(nodes, executor, context, stop=None, router=None):
    """
    Spin ``nodes`` on ``executor`` until shutdown, a stop signal or :func:`should_stop`.

    ``spin_once`` with a 0.1 s timeout, so that a signal is seen in time (see
    :func:`nnftsmc_ros.ros.runtime.spin_node`); with intra-process delivery (``router``, an
    :class:`~nnftsmc_ros.ros.intra_process.IntraProcess`) the queued deliveries run after
    each ``spin_once``, and ``spin_once`` does not wait while some are queued.
    """
    stop = stop if stop is not None else _STOP
    for node in nodes:
        executor.add_node(node)
    waiting = [n for n in nodes if _parameter(n, 'exit_on_done', False)]
    spin_once = executor.spin_once
    ok = context.ok
    try:
        while (ok() and not stop.is_set()
               and not (waiting and all(n.stop_requested for n in waiting))):
            try:
                if router is None:
                    spin_once(timeout_sec=0.1)
                elif router.cross_thread:
                    # Messages from arm_sim's loop thread: wait for them (up to 1 ms, then
                    # the executor's own events), as spin_once does not wake up for them.
                    spin_once(timeout_sec=0.0)
                    if not router.pending:
                        router.arrived.wait(CROSS_THREAD_POLL)
                        router.arrived.clear()
                    router.drain()
                else:
                    spin_once(timeout_sec=0.0 if router.pending else 0.1)
                    router.drain()
            except Exception:  # noqa: B902 - the context went away under the executor
                if context.ok() and not stop.is_set():
                    raise
                break
        if router is not None and ok():
            router.flush()  # what is queued now (e.g. the last messages for the recorder)
    finally:
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception:  # noqa: B902 - the context is already gone
                pass


def stop_nodes(nodes):
    """Stop the nodes, arm_sim first (its loop), the recorder last (it finalises the bag)."""
    for node in reversed(nodes):
        on_exit = getattr(node, 'on_exit', None)
        try:
            if on_exit is not None:
                on_exit()
        except Exception as exc:  # noqa: B902 - stop the others whatever happens
            sys.stderr.write(f'{NODE_NAME}: {node.get_name()}.on_exit failed: {exc!r}\n')
    for node in reversed(nodes):
        _destroy(node)


def main(args=None):
    """Run the composed graph until it ends or is stopped; return 0 (exit 1 if it cannot start)."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _on_stop_signal)
    argv = list(sys.argv if args is None else args)
    if bad_command_line(NODE_NAME, argv):
        sys.exit(1)
    options = parse_args(argv)
    if _STOP.is_set():
        names = ', '.join(signal.Signals(s).name for s in STOP_SIGNALS)
        sys.stderr.write(f'{NODE_NAME}: stopped by {names} before it started\n')
        return 0
    profile, router = None, None
    if options.intra_process:
        try:
            profile = ignore_local_endpoints()
        except RuntimeError as exc:
            sys.stderr.write(f'{NODE_NAME}: {exc}; delivering over DDS\n')
    if not init_rclpy(NODE_NAME, argv):
        sys.exit(1)
    context = rclpy.get_default_context()
    log = rclpy.logging.get_logger(NODE_NAME)
    if profile is not None:
        router = IntraProcess().install()
    nodes, executor, code = [], None, 0
    try:
        try:
            nodes = make_nodes(options.record,
                               on_made=router.add_node if router is not None else None)
        except (ValueError, KeyError, OSError, BagError, ParameterException) as exc:
            log.error(start_error(exc))
            code = 1
            return code
        sim, controller = nodes[-1], nodes[-2]
        kind = sim.get_parameter('executor').value
        if controller.get_parameter('executor').value != kind:
            log.warning(f"one executor for the process: arm_sim's {kind!r} (the controller "
                        f'asked for {controller.get_parameter("executor").value!r})')
        executor = make_executor(kind, context=context)
        apply_process_levers(nodes, _Logged(log))
        gc.collect()
        gc.freeze()  # the long-lived objects out of the collector's full passes
        if any(_parameter(n, 'gc_disable', False) for n in nodes):
            gc.disable()  # young collections from a 1 s timer instead
            sim.create_timer(1.0, lambda: gc.collect(0))
        if router is not None:
            router.wake_with(executor)
        log.info(f'running {", ".join(n.get_name() for n in nodes)} in one process '
                 f'(pid {os.getpid()}, {kind} executor, '
                 f'{"intra-process" if router is not None else "DDS"} delivery)')
        if not _STOP.is_set():
            spin_nodes(nodes, executor, context, router=router)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        faulthandler.dump_traceback_later(STOP_DUMP_AFTER, exit=False)
        started = time.monotonic()
        stop_nodes(nodes)
        shutdown_executor(executor)
        if router is not None:
            router.uninstall()
        if profile is not None:
            os.remove(profile)
        faulthandler.cancel_dump_traceback_later()
        if nodes:
            sys.stderr.write(f'{NODE_NAME}: stopped in {time.monotonic() - started:.2f} s\n')
        if code:
            sys.exit(code)
    return 0


class _Logged:
    """A stand-in node for the runtime helpers that only log (``get_logger``)."""

    def __init__(self, logger):
        self._logger = logger

    def get_logger(self):
        return self._logger


if __name__ == '__main__':
    sys.exit(main())
