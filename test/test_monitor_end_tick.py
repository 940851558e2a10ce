"""
The episode monitor against a peer: ``done`` only at the end tick of a consistent timeline.

A peer node latches ``/arm_sim/done = true`` at once and publishes ``/joint_states``; the
monitor (in its own context) reports the episode only when the state of the scenario's end
tick arrives on the timeline of the states before it; a forged state stamped at the end tick
4,999 ticks ahead of the last one is rejected (the controller's Timeline).
"""

import time

from nnftsmc_ros.harness.monitor import GraphMonitor
from nnftsmc_ros.names import DONE_TOPIC, JOINT_STATES_TOPIC
import pytest

pytestmark = pytest.mark.ros

STEPS = 5000  # 5 s at dt = 1 ms


def test_monitor_takes_done_only_at_the_end_tick_of_the_timeline(ros):
    from nnftsmc_ros.ros.messages import tick_to_stamp
    from nnftsmc_ros.ros.qos import latched_qos, stream_qos
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool
    ended = []
    monitor = GraphMonitor(ended.append, STEPS, 0.001, name='test_monitor',
                           wait_for_state=False)
    try:
        peer = ros.add(Node('peer', context=ros.context))
        done_pub = peer.create_publisher(Bool, DONE_TOPIC, latched_qos())
        state_pub = peer.create_publisher(JointState, JOINT_STATES_TOPIC, stream_qos(10))
        # Both ends matched: our writers see the monitor's readers, and the monitor's node
        # sees our state writer (a state sent before that may be lost under load).
        assert ros.spin_until(lambda: done_pub.get_subscription_count() >= 1
                              and state_pub.get_subscription_count() >= 1
                              and monitor.node.count_publishers(JOINT_STATES_TOPIC) >= 1,
                              timeout=30.0)
        forged = Bool()
        forged.data = True
        done_pub.publish(forged)
        assert ros.spin_until(lambda: monitor.early_at == [None], timeout=10.0)

        def state(k):
            msg = JointState()
            msg.name = ['joint1', 'joint2']
            msg.position, msg.velocity = [0.0, 0.0], [0.0, 0.0]
            tick_to_stamp(k, 1_000_000, msg.header.stamp)
            state_pub.publish(msg)

        state(0)
        state(STEPS)  # forged: 5,000 ticks after tick 0, beyond the 1 s jump
        assert ros.spin_until(lambda: monitor.rejected_states == 1, timeout=10.0)
        for k in range(500, STEPS, 500):  # the run goes on, 0.5 s per state
            state(k)
        ros.spin_for(1.5)  # more than the monitor's SETTLE
        assert ended == []  # neither the forged done nor the forged state ended it
        state(STEPS)  # the real final state: 500 ticks after the last
        assert ros.spin_until(lambda: ended, timeout=10.0)
        assert ended == [None]  # no /controller/state rows here
        assert monitor.rejected_states == 1
        time.sleep(0.5)
        assert len(ended) == 1
    finally:
        monitor.close()
