"""
intra_process.has_readers: what a composed node skips building, and what it must not skip.

In-process (private rclpy contexts).  The router is installed for each test and removed in
its ``finally`` (it patches the rclpy classes process-wide); the Fast DDS profile that makes
a composed process ignore its own endpoints is not set here (it would stay for the rest of
the worker's tests), so DDS also delivers locally: the router's own count of local routes
is what is checked.
"""

import time

from nnftsmc_ros.ros import intra_process
from nnftsmc_ros.ros.intra_process import has_readers, IntraProcess, REMOTE_CHECK_PERIOD
from nnftsmc_ros.ros.qos import latched_qos, stream_qos
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from ros_graph_test_utils import Ros
from std_msgs.msg import Bool, Float64MultiArray

pytestmark = pytest.mark.ros


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_has_readers_local_routes_latched_and_without_router():
    """No router: True; a router: local subscriptions, latched topics, never a stale route."""
    ros = Ros()
    router = None
    try:
        node = ros.add(Node('has_readers_pub', context=ros.context))
        stream = node.create_publisher(Float64MultiArray, '/has_readers_test', stream_qos(1))
        assert has_readers(stream)  # separate processes: publish as before, DDS decides
        router = IntraProcess().install()
        router.add_node(node)
        assert intra_process._ACTIVE is router
        latched = node.create_publisher(Bool, '/has_readers_latched', latched_qos())
        assert has_readers(latched)  # kept for a subscription that comes later
        assert not has_readers(stream)  # no local subscription, no other process
        other = ros.add(Node('has_readers_sub', context=ros.context))
        router.add_node(other)
        got = []
        sub = other.create_subscription(Float64MultiArray, '/has_readers_test', got.append,
                                        stream_qos(1))
        assert has_readers(stream)  # at once: the routes follow create_subscription
        msg = Float64MultiArray()
        msg.data = [1.0, 2.0]
        stream.publish(msg)
        router.drain()
        assert [list(m.data) for m in got] == [[1.0, 2.0]]  # the published object itself
        other.destroy_subscription(sub)
        assert not router._routes_of(stream)  # the route went at once; DDS saw the local
        assert _wait(lambda: not has_readers(stream))  # sub too (no profile): it unmatches
        router.uninstall()
        assert intra_process._ACTIVE is None and has_readers(stream)
        router = None
    finally:
        if router is not None:
            router.uninstall()
        ros.close()


def test_has_readers_sees_a_reader_in_another_participant():
    """A DDS reader outside the router's nodes (another process in a real run) counts."""
    ros = Ros()
    remote = Context()
    rclpy.init(context=remote)
    reader = None
    router = IntraProcess().install()
    try:
        node = ros.add(Node('has_readers_local', context=ros.context))
        router.add_node(node)
        pub = node.create_publisher(Float64MultiArray, '/has_readers_remote', stream_qos(1))
        assert not has_readers(pub)
        reader = Node('has_readers_remote_reader', context=remote)
        reader.create_subscription(Float64MultiArray, '/has_readers_remote', lambda m: None,
                                   stream_qos(1))
        # Discovery takes a while on a loaded machine; the router re-reads the DDS count once
        # every REMOTE_CHECK_PERIOD s.
        assert _wait(lambda: has_readers(pub)), 'the other participant was never seen'
        reader.destroy_node()
        reader = None
        assert _wait(lambda: not has_readers(pub))
        time.sleep(2 * REMOTE_CHECK_PERIOD)
        assert not has_readers(pub)
    finally:
        router.uninstall()
        if reader is not None:
            reader.destroy_node()
        rclpy.try_shutdown(context=remote)
        ros.close()
