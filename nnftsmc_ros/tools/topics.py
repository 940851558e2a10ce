"""
What the echo and plot tools share: message classes, a private ROS session, graph look-ups.

- :func:`message_class` imports a message class from ``pkg/msg/Type`` (or ``pkg/Type``).
- :class:`RosSession` is a private rclpy context + node + executor, shut down on exit.
- :func:`wait_for_types` waits (bounded) until topics appear in the graph and returns
  their types; :func:`subscriber_qos` adapts to what the publishers offer, as
  ``ros2 topic echo`` does.
- :func:`read_bag` yields deserialized messages of some topics of a rosbag2 MCAP bag.
- :func:`signals_raise` turns SIGINT / SIGTERM into KeyboardInterrupt while a tool runs,
  never inside rclpy: while the tool is in an rclpy call of a :class:`RosSession` (spinning,
  starting, closing) the signal is only noted, and the call's return raises it.  A
  KeyboardInterrupt raised inside rclpy's executor or a pybind11 conversion came out as a
  pybind11 "Unable to convert call argument" error, an AttributeError of a Task, or was
  swallowed (issue 25 item 3); rclpy's own signal handlers are off in a session.
"""

import contextlib
import os
import signal
import sys
import threading
import time
from typing import Dict, Iterable, Iterator, List, Optional, Tuple

from nnftsmc_ros.bags import BagError, BagReader
from nnftsmc_ros.ros.messages import import_message_class
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

__all__ = [
    'ToolError', 'message_class', 'RosSession', 'wait_for_types', 'subscriber_qos',
    'read_bag', 'bag_topics', 'signals_raise', 'split_ros_args', 'run_session_verb',
    'inside_rclpy',
]


class ToolError(Exception):
    """A user-facing error of a tool: printed without a traceback, exit code 1."""


def message_class(type_name: str):
    """
    Return the Python class of a message type ``pkg/msg/Type`` (or ``pkg/Type``).

    Raises ToolError saying which package or type could not be imported.
    """
    try:
        return import_message_class(type_name)
    except ImportError as err:
        raise ToolError(f'cannot load message type {type_name!r}: {err}') from None


def split_ros_args(args: Optional[List[str]]) -> Tuple[List[str], List[str]]:
    """Return (tool arguments without ``--ros-args ...``, all arguments for rclpy.init)."""
    full = list(sys.argv[1:] if args is None else args)
    try:
        return remove_ros_args(['tool'] + full)[1:], full
    except Exception as err:  # noqa: B902 - rclpy's UnknownROSArgsError and others
        prog = os.path.basename(sys.argv[0] or 'nnftsmc')
        sys.stderr.write(f'{prog}: error: bad --ros-args section ({err}); put the options of '
                         'the tool before --ros-args, or end the ROS arguments with --\n')
        raise SystemExit(2) from None


class RosSession:
    """
    A private rclpy context with one node and a single-threaded executor.

    Use as a context manager; leaving it destroys the node and shuts the context down, so
    a tool can run inside another rclpy program (e.g. a test) without touching its context.
    """

    def __init__(self, node_name: str, ros_args: Optional[List[str]] = None):
        """Create the context, the node (anonymous name) and the executor."""
        self.context = rclpy.Context()
        with inside_rclpy(raise_after=False):
            rclpy.init(args=['tool'] + list(ros_args or []), context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)
            try:
                name = (f'{node_name}_{threading.get_native_id()}_'
                        f'{int(time.time() * 1e3) % 100000}')
                self.node = rclpy.create_node(name, context=self.context,
                                              start_parameter_services=False)
                self.executor = SingleThreadedExecutor(context=self.context)
                self.executor.add_node(self.node)
            except BaseException:
                self.context.try_shutdown()
                raise
        try:
            raise_pending()
        except KeyboardInterrupt:
            self.close()
            raise

    def ok(self) -> bool:
        """Return whether the context is still running."""
        return self.context.ok()

    def spin_once(self, timeout: float = 0.1):
        """Process at most one pending callback, waiting up to ``timeout`` s."""
        with inside_rclpy():
            self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, seconds: float, until=None):
        """Spin for ``seconds`` (wall time) or until ``until()`` is true."""
        end = time.monotonic() + seconds
        while self.ok() and time.monotonic() < end:
            if until is not None and until():
                return
            self.spin_once(min(0.05, max(0.0, end - time.monotonic())))

    def close(self):
        """Destroy the node and shut the context down (idempotent; a signal waits for it)."""
        with inside_rclpy(raise_after=False):
            self._close()

    def _close(self):
        try:
            self.executor.shutdown(timeout_sec=0.5)
        except Exception:  # noqa: B902 - closing anyway
            pass
        try:
            self.node.destroy_node()
        except Exception:  # noqa: B902 - closing anyway
            pass
        self.context.try_shutdown()

    def __enter__(self):
        """Return the session."""
        return self

    def __exit__(self, *exc):
        """Close the session."""
        self.close()
        return False


def wait_for_types(session: RosSession, topics: Iterable[str], timeout: float,
                   given: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """
    Return ``{topic: 'pkg/msg/Type'}`` once every topic is in the graph (bounded wait).

    ``given`` types are taken as is.  Raises ToolError listing the topics that do exist
    when one does not appear within ``timeout`` s, or has several types.
    """
    wanted = [t for t in topics if not (given and t in given)]
    result = dict(given or {})
    end = time.monotonic() + max(0.0, timeout)
    while True:
        graph = dict(session.node.get_topic_names_and_types())
        for topic in wanted:
            types = graph.get(topic)
            if types:
                if len(types) > 1:
                    raise ToolError(f'topic {topic!r} has several types ({", ".join(types)}); '
                                    'choose one with --type')
                result[topic] = types[0]
        missing = [t for t in wanted if t not in result]
        if not missing:
            return result
        if time.monotonic() >= end or not session.ok():
            listed = ', '.join(sorted(graph)) or 'none'
            raise ToolError(
                f'topic {missing[0]!r} did not appear within {timeout:g} s (ROS_DOMAIN_ID, '
                f'ROS_AUTOMATIC_DISCOVERY_RANGE?); topics seen: {listed}')
        session.spin_once(0.1)


def subscriber_qos(session: RosSession, topic: str, depth: int = 100) -> QoSProfile:
    """
    Return a QoS that matches every publisher of ``topic`` (as ``ros2 topic echo`` does).

    Reliable only if all publishers are reliable, transient local only if all are;
    reliable + volatile when there is no publisher yet.
    """
    infos = session.node.get_publishers_info_by_topic(topic)
    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    transient = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def bag_topics(path: str) -> Dict[str, str]:
    """Return ``{topic: type}`` of a bag (raises ToolError when it cannot be opened)."""
    try:
        reader = BagReader(path)
        return {t.name: t.msgtype for t in reader.topics()}
    except BagError as err:
        raise ToolError(str(err)) from None


def read_bag(path: str, topics: Iterable[str],
             types: Optional[Dict[str, str]] = None) -> Iterator[Tuple[str, object, int]]:
    """
    Yield ``(topic, message, log_time_ns)`` for the messages of ``topics`` in a bag.

    The bag is a rosbag2 MCAP directory or a bare .mcap file (see nnftsmc_ros.bags);
    ``types`` overrides the recorded type of a topic.  Raises ToolError when a topic is not
    in the bag (listing those that are) or a type cannot be loaded.
    """
    wanted = list(topics)
    recorded = bag_topics(path)
    for topic in wanted:
        if topic not in recorded:
            listed = ', '.join(f'{k} [{v}]' for k, v in sorted(recorded.items())) or 'none'
            raise ToolError(f'topic {topic!r} is not in bag {path!r}; topics: {listed}')
    classes = {}
    for topic in wanted:
        type_name = (types or {}).get(topic) or recorded[topic]
        classes[topic] = message_class(type_name)
    reader = BagReader(path)
    for item in reader.messages(wanted):
        klass = classes.get(item.topic)
        if klass is None:
            continue
        try:
            msg = deserialize_message(item.data, klass)
        except Exception as err:  # noqa: B902 - the C layer raises various types
            raise ToolError(f'cannot deserialize a message of {item.topic!r} as '
                            f'{klass.__module__}.{klass.__name__}: {err}') from None
        yield item.topic, msg, item.log_time


def run_session_verb(name: str, ros_args: List[str], verb, args,
                     errors: Tuple[type, ...] = (ToolError,)) -> int:
    """
    Run ``verb(args, session)`` in a :class:`RosSession` named ``name``; return the exit code.

    The verb's own code, or 130 on Ctrl-C (``<name>: interrupted``), 1 on one of ``errors``
    (``<name>: error: <what>``, one line), 0 when the reader of the output went away.
    """
    from nnftsmc_ros.param_values import cut
    try:
        with signals_raise():
            with RosSession(name, ros_args) as session:
                return verb(args, session)
    except KeyboardInterrupt:
        sys.stderr.write(f'{name}: interrupted\n')
        return 130
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)  # no second error at exit
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except errors as err:
        sys.stderr.write(f'{name}: error: {cut(err, 300)}\n')
        return 1


#: Signals that came while the main thread was inside rclpy (see :func:`inside_rclpy`).
_PENDING = []
_DEPTH = [0]
_HANDLING = [False]


@contextlib.contextmanager
def inside_rclpy(raise_after=True):
    """
    Mark an rclpy call of the main thread: a signal meanwhile is noted, raised after it.

    Under :func:`signals_raise`, a SIGINT / SIGTERM that comes inside the block does not
    raise there (inside rclpy's executor or a pybind11 conversion it would come out as
    another error, or be lost); the block's end raises KeyboardInterrupt instead
    (``raise_after``; else the signal stays pending for the next block's end).
    """
    _DEPTH[0] += 1
    try:
        yield
    finally:
        _DEPTH[0] -= 1
    if raise_after:
        raise_pending()


def raise_pending():
    """Raise KeyboardInterrupt if a signal came inside rclpy under :func:`signals_raise`."""
    if _DEPTH[0] == 0 and _PENDING and _HANDLING[0]:
        raise KeyboardInterrupt(signal.Signals(_PENDING[0]).name)


@contextlib.contextmanager
def signals_raise():
    """
    While active, SIGINT and SIGTERM raise KeyboardInterrupt in the main thread.

    Raised at once in the tool's own code; inside an rclpy call (:func:`inside_rclpy`) noted
    and raised when the call returns (within its timeout, 0.1 s for a spin).  Outside the
    main thread this does nothing.  The previous handlers are restored, unless a signal came:
    the tool is leaving, and a second Ctrl-C is then ignored (it ended the process by SIGINT
    instead of exit code 130).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _PENDING.append(signum)
        if _DEPTH[0] == 0:
            raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    _HANDLING[0] = True
    del _PENDING[:]
    try:
        yield
    finally:
        _HANDLING[0] = False
        for sig, old in previous.items():
            signal.signal(sig, signal.SIG_IGN if _PENDING else old)
