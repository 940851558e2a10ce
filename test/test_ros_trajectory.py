"""
The controller's trajectory input and its driver mode, in process (private rclpy Context).

The driver is not arm_sim: a small node of the test with its own joint names (shoulder,
elbow), wall-clock stamps with jitter, integrating the paper's plant with the commands.
"""

import time

from builtin_interfaces.msg import Duration
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_plant
from nnftsmc_ros.names import CONTROLLER_STATE_TRAJECTORY_TOPIC, JOINT_TRAJECTORY_TOPIC
from nnftsmc_ros.nodes.controller import Controller
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_graph_test_utils import Probe
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = pytest.mark.ros

DRIVER = ('shoulder', 'elbow')


def make_controller(ros, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(Controller(context=ros.context, parameter_overrides=overrides))


def trajectory(names, points, stamp_ns=0):
    """Return a JointTrajectory; points: (positions, velocities, accelerations, t s)."""
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.joint_names = list(names)
    for p, v, a, t in points:
        point = JointTrajectoryPoint()
        point.positions, point.velocities, point.accelerations = list(p), list(v), list(a)
        point.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
        msg.points.append(point)
    return msg


class Watcher(Node):
    """Publishes trajectories, records ~/controller_state."""

    def __init__(self, context):
        """Wire the two topics."""
        super().__init__('watcher', context=context)
        self.progress = []
        self.pub = self.create_publisher(JointTrajectory, JOINT_TRAJECTORY_TOPIC, 10)
        self.create_subscription(JointTrajectory, CONTROLLER_STATE_TRAJECTORY_TOPIC,
                                 self.progress.append, 10)


def test_lockstep_topic_input_replaces_the_reference_and_reports_progress(ros):
    ctl = make_controller(ros, controller_state_every=1, warn_period=0.0,
                          trajectory_rate=1.0)
    probe, watcher = ros.add(Probe(ros.context)), ros.add(Watcher(ros.context))
    assert ros.spin_until(lambda: ctl.state_sub.get_publisher_count() >= 1
                          and ctl.command_pub.get_subscription_count() >= 1
                          and ctl.trajectory_sub.get_publisher_count() >= 1
                          and ctl.controller_state_pub.get_subscription_count() >= 1)
    q = (0.0, 0.0)
    for k in range(3):
        probe.state(k, q, q)
        assert ros.spin_until(lambda: len(probe.commands) == k + 1)
    bad = ((('joint1', 'wrist'), 'refused_joints'), (('joint1',), 'refused_joints'))
    for names, counter in bad:
        watcher.pub.publish(trajectory(names, [((0.5,) * len(names), (), (), 1.0)]))
        assert ros.spin_until(lambda: ctl.core.follower.counters[counter] >= 1)
    watcher.pub.publish(trajectory(('joint2', 'joint1'),
                                   [((-0.4, 0.6), (0.0, 0.0), (0.0, 0.0), 0.2)]))
    assert ros.spin_until(lambda: ctl.core.follower.pending is not None)
    for k in range(3, 300):
        probe.state(k, q, q)
        assert ros.spin_until(lambda: len(probe.commands) == k + 1)
    assert ros.spin_until(lambda: len(probe.references) == 300 and len(watcher.progress) == 300)
    ref = probe.references[-1]
    assert tuple(ref.position) == (0.6, -0.4) and tuple(ref.velocity) == (0.0, 0.0)
    jumps = np.abs(np.diff([r.position for r in probe.references], axis=0)).max()
    assert jumps < 0.02  # from sin(t) at tick 2 to the point: no jump (< 20 rad/s * 1 ms)
    last = watcher.progress[-1]
    assert last.joint_names == ['joint1', 'joint2'] and len(last.points) == 4
    reference, feedback, error, output = last.points
    assert tuple(reference.positions) == (0.6, -0.4)
    assert tuple(feedback.positions) == q
    assert tuple(error.positions) == (0.6, -0.4)  # JTC's sign: reference - feedback
    assert tuple(output.effort) == tuple(probe.commands[-1])
    assert (reference.time_from_start.sec, reference.time_from_start.nanosec) == \
        (0, 299_000_000)
    assert ctl.core.follower.counters['accepted'] == 1
    # A flood: 40 at once, 1 per second taken on average (bursts of 10).
    counters = ctl.core.follower.counters
    for i in range(40):
        watcher.pub.publish(trajectory(('joint1', 'joint2'), [((0.6, -0.4), (), (), 0.1)]))
        assert ros.spin_until(lambda: counters['accepted'] + counters['refused_flood'] == i + 2)
    assert counters['refused_flood'] >= 25  # 7 tokens left, refills: 1 per second


class Driver(Node):
    """A driver of its own: the paper's plant, wall-clock stamps, jitter, its joint names."""

    def __init__(self, context, q0):
        """Start the plant at rest at q0."""
        super().__init__('my_driver', context=context)
        self.plant = build_plant(load_scenario())
        self.plant.reset(q0, (0.0, 0.0))
        self.commands = []
        self.tau = (0.0, 0.0)
        self.rng = np.random.default_rng(5)
        self.pub = self.create_publisher(JointState, '/joint_states', 10)
        self.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                 lambda m: self.commands.append(tuple(m.data)), 10)
        self.start = time.time_ns()
        self.n = 0

    def publish(self):
        """
        Publish the plant's state, elbow first, stamped on the wall clock with jitter.

        The stamp is the sample time: the wall clock at the start plus the plant's time
        (one 1 ms step per state), +/- 0.2 ms of jitter, as a driver stamps its samples.
        """
        x = self.plant.x
        msg = JointState()
        stamp = self.start + self.n * 1_000_000 + int(self.rng.uniform(-2e5, 2e5))
        self.n += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        msg.name = [DRIVER[1], DRIVER[0]]
        msg.position = [x[1], x[0]]
        msg.velocity = [x[3], x[2]]
        msg.effort = [self.tau[1], self.tau[0]]
        self.pub.publish(msg)

    def step(self):
        """Apply the last command over one plant step."""
        self.tau = self.plant.step(*self.commands[-1])


def test_driver_mode_holds_then_follows_a_trajectory_with_its_own_names(ros):
    q0 = (0.2, 0.1)
    ctl = make_controller(ros, mode='driver', joint_names=list(DRIVER),
                          control_law='tde_nnftsmc', max_period=1000.0,
                          controller_state_every=1)
    driver, watcher = ros.add(Driver(ros.context, q0)), ros.add(Watcher(ros.context))
    assert ros.spin_until(lambda: ctl.state_sub.get_publisher_count() >= 1
                          and ctl.command_pub.get_subscription_count() >= 1
                          and ctl.trajectory_sub.get_publisher_count() >= 1
                          and ctl.controller_state_pub.get_subscription_count() >= 1)
    target = (0.5, -0.3)

    def run(states):
        for _ in range(states):
            n = len(driver.commands)
            driver.publish()
            assert ros.spin_until(lambda: len(driver.commands) == n + 1)
            driver.step()
    run(300)  # no trajectory: hold the first position (against gravity)
    assert ctl.core.reference == (q0, (0.0, 0.0))
    assert np.abs(np.subtract(driver.plant.x[:2], q0)).max() < 5e-3
    watcher.pub.publish(trajectory(DRIVER, [(target, (0.0, 0.0), (0.0, 0.0), 0.3)]))
    assert ros.spin_until(lambda: ctl.core.follower.pending is not None)
    run(1200)
    assert ctl.core.follower.status() == 'holding' and ctl.core.reference == (target,
                                                                              (0.0, 0.0))
    assert np.abs(np.subtract(driver.plant.x[:2], target)).max() < 5e-3
    assert ros.spin_until(lambda: len(watcher.progress) >= 1500)
    last = watcher.progress[-1]
    assert last.joint_names == list(DRIVER)
    assert np.abs(last.points[2].positions).max() < 5e-3
    counters = ctl.counters
    assert counters['ticks'] == 1500 and counters['episodes'] == 1
    assert sum(v for key, v in counters.items() if key.startswith('rejected_')) == 0
    summary = ctl.core.stamps.summary()
    assert 0.0008 <= summary['period_p50'] <= 0.0012  # measured from the stamps
