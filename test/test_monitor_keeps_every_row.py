"""
The episode report of a monitor slower than the graph: late, but from every tick.

A composed lockstep graph outruns bringup's monitor (another process, a Python executor):
with readers of depth 1,000 the report came from 6,722 of 10,000 ticks.  Here the monitor's
spin thread is stalled (its lock held) while a peer publishes a whole episode of
``/controller/state`` rows and ``/joint_states`` and latches ``done``; once released, the
monitor must report the episode from all of its ticks (a depth-1,000 reader keeps at most
the last 1,000 rows).  Nothing is timed: the waits bound a hang.
"""

from nnftsmc_ros.harness.monitor import format_summary, GraphMonitor, MAX_QUEUE, queue_depth
from nnftsmc_ros.names import CONTROLLER_STATE_TOPIC, DONE_TOPIC, JOINT_STATES_TOPIC
import pytest

pytestmark = pytest.mark.ros

STEPS = 3000  # 3 s at dt = 1 ms: three times the old reader depth
N = 2


def test_queue_depth_holds_an_episode_and_is_capped():
    assert queue_depth(10000) >= 10001 and queue_depth(STEPS) >= STEPS + 1
    assert queue_depth(None) == 1000 and queue_depth(10 ** 9) == MAX_QUEUE


def test_a_stalled_monitor_reports_every_tick_of_the_episode(ros):
    from nnftsmc_ros.ros.messages import tick_to_stamp
    from nnftsmc_ros.ros.qos import latched_qos, stream_qos
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Float64MultiArray
    ended = []
    monitor = GraphMonitor(ended.append, STEPS, 0.001, name='test_monitor_rows',
                           wait_for_state=False)
    try:
        peer = ros.add(Node('peer_rows', context=ros.context))
        done_pub = peer.create_publisher(Bool, DONE_TOPIC, latched_qos())
        # The publisher depth bringup gives the controller (publisher_depth 1000).
        row_pub = peer.create_publisher(Float64MultiArray, CONTROLLER_STATE_TOPIC,
                                        stream_qos(1000))
        state_pub = peer.create_publisher(JointState, JOINT_STATES_TOPIC, stream_qos(1000))
        assert ros.spin_until(lambda: done_pub.get_subscription_count() >= 1
                              and row_pub.get_subscription_count() >= 1
                              and state_pub.get_subscription_count() >= 1
                              and monitor.node.count_publishers(JOINT_STATES_TOPIC) >= 1
                              and monitor.node.count_publishers(CONTROLLER_STATE_TOPIC) >= 1,
                              timeout=30.0)

        def publish_tick(k):
            state = JointState()
            state.name = [f'joint{j + 1}' for j in range(N)]
            state.position, state.velocity = [0.0] * N, [0.0] * N
            tick_to_stamp(k, 1_000_000, state.header.stamp)
            state_pub.publish(state)
            if k < STEPS:  # k, t, s (n), e1 (n), e2 (n), a (n), version, compute_us
                row = Float64MultiArray()
                e1 = 1e-3 * (1 + k % 7)
                row.data = [float(k), k * 1e-3] + [0.0] * N + [e1] * N + [0.0] * N \
                    + [1.0] * N + [0.0, 0.0]
                row_pub.publish(row)

        with monitor._lock:  # the monitor's spin thread stops at its next row
            for k in range(STEPS + 1):
                publish_tick(k)
                if k % 250 == 0:
                    ros.spin_for(0.02)  # no burst of the writers' history (depth 1000)
            done = Bool()
            done.data = True
            done_pub.publish(done)
            ros.spin_for(0.5)  # the rows are in the monitor's reader (not taken yet)
        assert ros.spin_until(lambda: ended, timeout=120.0)  # bounds a hang
        summary = ended[0]
        assert summary is not None and summary['ticks'] == STEPS, format_summary(summary)
        assert 'only' not in format_summary(summary)
        expected = (sum((1e-3 * (1 + k % 7)) ** 2 for k in range(STEPS)) / STEPS) ** 0.5
        assert summary['rms_position'] == pytest.approx([expected] * N, rel=1e-12)
        assert summary['mean_abs_a'] == pytest.approx([1.0] * N)
        ros.spin_for(0.6)  # more than SETTLE: one report only
        assert len(ended) == 1
    finally:
        monitor.close()
