"""A callback drains every waiting message, not one per executor cycle (ros/drain.py)."""

import time

import pytest

pytestmark = pytest.mark.ros


def test_one_callback_takes_every_waiting_message(ros):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from nnftsmc_ros.ros.drain import drain, take_pending
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub_node = ros.add(rclpy.create_node('drain_pub', context=ros.context))
    sub_node = ros.add(rclpy.create_node('drain_sub', context=ros.context))
    pub = pub_node.create_publisher(Float64MultiArray, 'drain_probe', qos)
    got, calls = [], []

    def callback(msg):
        calls.append(1)
        got.append(msg.data[0])
        drain(sub, lambda m: got.append(m.data[0]))

    sub = sub_node.create_subscription(Float64MultiArray, 'drain_probe', callback, qos)
    assert ros.spin_until(lambda: pub.get_subscription_count() == 1, 10.0)
    assert take_pending(sub) is None  # nothing waiting
    for k in range(30):
        pub.publish(Float64MultiArray(data=[float(k)]))
    deadline = time.monotonic() + 5.0
    while not pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.1)):
        assert time.monotonic() < deadline, 'the reader did not acknowledge 30 messages'
    ros.spin_until(lambda: calls, 5.0)
    assert len(calls) == 1, 'the executor called back more than once'
    assert got == [float(k) for k in range(30)]  # all of them, in order, in one callback
    assert take_pending(sub) is None
