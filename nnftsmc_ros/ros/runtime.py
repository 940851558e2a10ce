"""
Process runtime shared by the nodes: stop signals, executors, the spin loop, real-time levers.

Time stamps and message conversions are in :mod:`nnftsmc_ros.ros.messages`, QoS in
:mod:`nnftsmc_ros.ros.qos`, names in :mod:`nnftsmc_ros.names`.
"""

import faulthandler
import functools
import gc
import os
import signal
import sys
import threading
import time

from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from .stop import _on_stop_signal, _STOP, defer_stop_signals, STOP_SIGNALS  # noqa: F401
from ..names import EXECUTORS
from ..param_values import check_overrides, cut

#: s; a node still stopping after this long dumps every thread's stack to stderr.
STOP_DUMP_AFTER = 4.0

#: s; how long a node leaving on its own waits for its messages to be acknowledged.  A
#: sample lost under CPU load (a full shared-memory port) is only repaired after the
#: writer's next periodic heartbeat (Fast DDS: every 3 s), and a reliable reader holds back
#: everything after the gap until then: this covers one heartbeat period and the repair.
ACK_TIMEOUT = 5.0
#: s; the same after SIGINT / SIGTERM (a supervisor escalates after its own timeout).
ACK_TIMEOUT_SIGNALLED = 0.2


def wait_for_acks(publishers, timeout=None):
    """
    Wait until every reliable publisher's data is acknowledged; return whether it was.

    Called before a node leaves (``on_exit``), so that a slow reader such as a recorder
    still gets the last messages.  ``timeout`` (s, for all publishers together) defaults to
    :data:`ACK_TIMEOUT`, or :data:`ACK_TIMEOUT_SIGNALLED` once a stop signal came.
    """
    from rclpy.duration import Duration
    if timeout is None:
        timeout = ACK_TIMEOUT_SIGNALLED if STOP_SIGNALS else ACK_TIMEOUT
    end = time.monotonic() + timeout
    ok = True
    for pub in publishers:
        left = max(0.0, end - time.monotonic())
        try:
            ok = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and ok
        except Exception:  # noqa: B902 - a publisher or context already gone
            ok = False
    return ok


def make_executor(kind, context=None):
    """Return an executor: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f'executor must be one of {EXECUTORS}, got {kind!r}')


def spin_node(node, executor, stop=None):
    """
    Spin ``node`` until shutdown, a stop signal or ``node.stop_requested``.

    The EventsExecutor's ``spin()`` blocks inside C++ and never lets Python run the SIGINT /
    SIGTERM handlers, so the loop below calls ``spin_once`` with a timeout: a signal (which
    sets ``stop``), ``rclpy.shutdown`` or the node asking for it (``node.stop_requested``,
    e.g. ``exit_on_done``) ends the loop within 0.1 s.  An exception out of ``spin_once``
    once the stop has begun (the EventsExecutor raises e.g. ``RuntimeError: Unable to
    convert call argument`` when the context goes away under it) ends the loop quietly;
    before that it propagates.
    """
    stop = stop if stop is not None else _STOP
    executor.add_node(node)
    context = node.context
    try:
        while (context.ok() and not stop.is_set()
               and not getattr(node, 'stop_requested', False)):
            try:
                executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: B902 - see the docstring
                if context.ok() and not stop.is_set():
                    raise
                break
    finally:
        try:
            executor.remove_node(node)
        except Exception:  # noqa: B902 - the context is already gone
            pass


def run_main(node_class, args=None, on_start=None):
    """
    Run a node program: init, spin, stop on SIGINT / SIGTERM / ``stop_requested``, clean up.

    rclpy's own signal handlers are off: SIGINT and SIGTERM only set a flag (installed by
    :func:`defer_stop_signals`, also while the modules were still importing), the spin loop
    sees it within 0.1 s, and the node is then stopped from the main thread in order
    (``on_exit``, ``destroy_node``, executor shutdown, ``rclpy.shutdown``), so nothing is
    torn down while the executor runs.  A signal that came before the node existed ends the
    program with 0 before it starts.  A node that cannot start (a bad parameter: ValueError,
    KeyError, OSError from its constructor) logs the reason and the program exits 1 without a
    traceback (``node_class.START_ERRORS`` names more exception types meaning the same).
    A command line rcl cannot parse (a malformed ``-p name:=value``) or an override of the
    wrong type for a statically typed parameter ends it the same way, with one line.  Every
    node gets :func:`guard_parameters` (all-or-nothing sets, NOT_SET refused, long reasons
    cut).  ``on_start(node)`` runs once the node exists, before spinning.  The exit code is the
    node's ``exit_code`` attribute after the spin (0 if it has none).  Returns 0; exits with
    the non-zero code otherwise (``SystemExit``).
    """
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _on_stop_signal)
    code = 0
    name = getattr(node_class, 'NODE_NAME', node_class.__name__.lower())
    if _STOP.is_set():
        sys.stderr.write(f'{name}: stopped by {_signal_names()} before it started\n')
        return 0
    if not init_rclpy(name, args):
        sys.exit(1)
    node = None
    executor = None
    try:
        try:
            node = node_class()
        except (ValueError, KeyError, OSError, ParameterException) + tuple(
                getattr(node_class, 'START_ERRORS', ())) as exc:
            rclpy.logging.get_logger(name).error(start_error(exc))
            code = 1
            return code
        guard_parameters(node)
        executor = make_executor(node.get_parameter('executor').value
                                 if node.has_parameter('executor') else 'single')
        # Everything allocated so far (modules, the node) is long-lived: keep it out of the
        # collector's full passes, which otherwise pause the loop for milliseconds.
        gc.collect()
        gc.freeze()
        if _bool_parameter(node, 'gc_disable'):
            gc.disable()  # young collections from a 1 s timer instead (off the hot path)
            node.create_timer(1.0, lambda: gc.collect(0))
        if on_start is not None and not _STOP.is_set():
            on_start(node)
        if not _STOP.is_set():
            spin_node(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A stop that hangs (it should take well under a second) shows where: every
        # thread's stack goes to stderr after STOP_DUMP_AFTER s.
        faulthandler.dump_traceback_later(STOP_DUMP_AFTER, exit=False)
        if node is not None:
            try:
                node.on_exit()
            finally:
                node.destroy_node()
            code = code or int(getattr(node, 'exit_code', 0) or 0)
        shutdown_executor(executor)
        faulthandler.cancel_dump_traceback_later()
        if code:
            sys.exit(code)
    return 0


def init_rclpy(name, args=None, **kwargs):
    """
    ``rclpy.init`` with rclpy's signal handlers off; False (one line on stderr) if it fails.

    The ``-p`` overrides are checked first (:func:`bad_command_line`), so a malformed one is
    named in one line, ``<name>: error: bad parameter override ...``, instead of rcl's error
    and a traceback; anything else rcl refuses (an unknown ``--ros-args`` flag) gives its
    first line.
    """
    if bad_command_line(name, args):
        return False
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
        return True
    except (RuntimeError, ValueError) as exc:  # rcl's RCLError is a RuntimeError
        problem = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
        if type(exc).__name__ == 'UnknownROSArgsError':
            problem = f'unknown ROS arguments {problem} (after --ros-args)'
        sys.stderr.write(f'{name}: error: {cut(problem.split(", at /")[0])}\n')
        return False


def bad_command_line(name, args=None):
    """Say (one line on stderr) and return True if a ``-p`` override of ``args`` is malformed."""
    problem = check_overrides(list(sys.argv if args is None else args))
    if problem is not None:
        sys.stderr.write(f'{name}: error: {cut(problem)}\n')
    return problem is not None


def start_error(exc):
    """Return the one log line of a node that cannot start because of ``exc`` (cut)."""
    reason = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
    return f'cannot start: {type(exc).__name__}: {cut(reason)}'


def guard_parameters(node):
    """
    Make ``node``'s parameter services safe against any peer; return ``node``.

    - Every ``~/set_parameters`` call is all-or-nothing, as ``~/set_parameters_atomically``
      (rclpy sets the parameters of a call one by one: one good and one bad value applied
      the good one): refused, none is applied and every result carries the reason.
    - A NOT_SET value is refused for every parameter (rclpy undeclares the parameter:
      an operator's ``torque_limit`` would silently revert to the default and could not be
      set again).
    - Reasons are cut to :data:`nnftsmc_ros.param_values.MAX_ECHO` characters (a 1 MB
      value is not echoed back whole), and an exception out of the node's own check is a
      refusal with its one line, never a crash of the node.
    """
    node.add_on_set_parameters_callback(_refuse_not_set)
    own = getattr(node, '_parameter_service', None)  # rclpy's ParameterService
    handlers = {SetParameters: _set_all, SetParametersAtomically: _set_atomic}
    for service in list(node.services) if own is not None else ():
        handler = handlers.get(service.srv_type)
        if handler is not None and getattr(service.callback, '__self__', None) is own:
            service.callback = functools.partial(handler, node)
    return node


def _refuse_not_set(params):
    unset = [p.name for p in params if p.type_ == Parameter.Type.NOT_SET]
    if unset:
        return SetParametersResult(successful=False, reason=cut(
            f'{", ".join(unset)}: a parameter cannot be unset (NOT_SET); give it a value'))
    return SetParametersResult(successful=True)


def _apply_all(node, messages):
    """Set the parameter messages at once; return a SetParametersResult (reason cut)."""
    try:
        params = [Parameter.from_parameter_msg(p) for p in messages]
        result = node.set_parameters_atomically(params)
    except Exception as exc:  # noqa: B902 - a peer's request never crashes the node
        result = SetParametersResult(successful=False, reason=f'{type(exc).__name__}: {exc}')
    result.reason = cut(result.reason)
    if not result.successful:
        node.get_logger().warning(f'parameter change refused: {result.reason}',
                                  throttle_duration_sec=1.0)
    return result


def _set_all(node, request, response):
    result = _apply_all(node, request.parameters) if request.parameters else None
    if result is not None and not result.successful and len(request.parameters) > 1:
        result.reason = cut(f'none of the {len(request.parameters)} parameters was set: '
                            f'{result.reason}')
    response.results = [result] * len(request.parameters)
    return response


def _set_atomic(node, request, response):
    response.result = _apply_all(node, request.parameters)
    return response


def shutdown_executor(executor):
    """Shut ``executor`` (None: none) down, best effort within 1 s, then rclpy's context."""
    if executor is not None:
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: B902 - best effort while shutting down
            pass
    rclpy.try_shutdown()


def _bool_parameter(node, name):
    return node.has_parameter(name) and bool(node.get_parameter(name).value)


def apply_cpu_affinity(node, cpus):
    """Pin this process to ``cpus`` (a list of CPU numbers; empty: leave it); log the result."""
    cpus = [int(c) for c in (cpus or []) if str(c).strip() != '']
    if not cpus:
        return False
    try:
        os.sched_setaffinity(0, cpus)
    except (OSError, ValueError, AttributeError) as exc:
        node.get_logger().warning(f'cpu_affinity {cpus} not applied: {exc}')
        return False
    node.get_logger().info(f'running on CPUs {sorted(os.sched_getaffinity(0))}')
    return True


def set_realtime_priority(node, priority):
    """
    Give every thread of this process SCHED_FIFO ``priority``; else nice -10; else nothing.

    All threads, the middleware's receive threads included (they are on the path of every
    message); threads started later inherit it.  Returns 'fifo', 'nice' or None (warned).
    """
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = [0]
    try:
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            except ProcessLookupError:
                pass  # a thread that just ended
        node.get_logger().info(f'SCHED_FIFO priority {int(priority)} ({len(tids)} threads)')
        return 'fifo'
    except (OSError, AttributeError, ValueError) as exc:
        reason = exc
    try:
        os.nice(-10)
        node.get_logger().warning(f'SCHED_FIFO refused ({reason}); running at nice -10')
        return 'nice'
    except OSError as exc:
        node.get_logger().warning(f'SCHED_FIFO refused ({reason}), nice -10 too ({exc}): '
                                  'normal scheduling')
        return None


def _signal_names():
    return ', '.join(signal.Signals(s).name for s in STOP_SIGNALS) or 'a signal'
