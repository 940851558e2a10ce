"""
Plumbing shared by the arm_sim and controller nodes: time stamps, QoS, the spin loop.

Sim time is kept as an integer tick index k; the stamp of sample k is exactly
``k * dt_ns`` nanoseconds with ``dt_ns = round(dt * 1e9)``, and a receiver recovers k by
rounding ``stamp_ns / dt_ns``.  Both nodes then compute t_k = k * dt from the same float dt,
as the headless loop does, so lockstep over DDS reproduces it bit for bit.
"""

import gc
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Names of the arm's joints, in the order of every array on the topics.
JOINT_NAMES = ('joint1', 'joint2')
#: Executors a node's ``executor`` parameter may name.
EXECUTORS = ('events', 'single')


def dt_to_ns(dt):
    """Return the tick period dt (s) as whole nanoseconds (at least 1)."""
    return max(1, int(round(dt * 1e9)))


def tick_to_stamp(k, dt_ns, stamp):
    """Write the stamp of tick k (``k * dt_ns`` ns) into a builtin_interfaces/Time in place."""
    t_ns = k * dt_ns
    stamp.sec = t_ns // 1_000_000_000
    stamp.nanosec = t_ns % 1_000_000_000


def stamp_to_tick(stamp, dt_ns):
    """Return the tick index k nearest to a builtin_interfaces/Time."""
    t_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
    return (t_ns + dt_ns // 2) // dt_ns


def stream_qos(depth=1):
    """Return the QoS of the loop topics: reliable, volatile, keep last ``depth``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(1, int(depth)),
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos():
    """Return the QoS of a latched topic: reliable, transient local, keep last 1."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def wait_for_acks(publishers, timeout=2.0):
    """
    Wait (at most ``timeout`` s in all) until every reliable publisher's data is acknowledged.

    Called before a node leaves on its own (``exit_on_done``): a slow reader, such as a
    recorder, then still gets the last messages.  Returns whether all were acknowledged.
    """
    from rclpy.duration import Duration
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


def spin_node(node, executor):
    """
    Spin ``node`` until shutdown.

    The EventsExecutor's ``spin()`` blocks inside C++ and never lets Python run the SIGINT /
    SIGTERM handlers, so the loop below calls ``spin_once`` with a timeout: a signal or
    ``rclpy.shutdown`` then ends the loop within 0.1 s.  The loop also stops when the node
    asks for it (``node.stop_requested``, e.g. ``exit_on_done``).
    """
    executor.add_node(node)
    context = node.context
    try:
        while context.ok() and not getattr(node, 'stop_requested', False):
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)


def run_main(node_class, args=None):
    """Run a node the Jazzy way: init, spin, catch Ctrl-C / shutdown, destroy, shut down."""
    rclpy.init(args=args)
    node = None
    try:
        node = node_class()
        executor = make_executor(node.get_parameter('executor').value)
        # Everything allocated so far (modules, the node) is long-lived: keep it out of the
        # collector's full passes, which otherwise pause the loop for milliseconds.
        gc.collect()
        gc.freeze()
        spin_node(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.on_exit()
            node.destroy_node()
        rclpy.try_shutdown()
