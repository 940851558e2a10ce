"""Helpers of the arm_sim / controller tests: private contexts, a probe node, scenarios."""

import os
import subprocess
import sys
import time

# Keep every DDS participant of this test run to itself (see ../shared/notes/ros_on_pypi.md).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

from nnftsmc_ros.arm.scenario import default_scenario_path  # noqa: E402
from nnftsmc_ros.ros.messages import tick_to_stamp  # noqa: E402
from nnftsmc_ros.ros.qos import stream_qos  # noqa: E402
import rclpy  # noqa: E402 - after the environment above
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402
import yaml  # noqa: E402


def write_scenario(path, duration=0.5, **changes):
    """Write paper_default with another duration (and other top-level changes) to ``path``."""
    with open(default_scenario_path(), 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    data['duration'] = duration
    data.update(changes)
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(data, f)
    return str(path)


class Ros:
    """A private rclpy Context and an executor spun from the test thread."""

    def __init__(self, args=None):
        """Init the context (with ``args``, e.g. ``--ros-args --params-file``)."""
        self.context = Context()
        rclpy.init(context=self.context, args=args)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node):
        """Spin ``node`` too and return it."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, predicate, timeout=5.0):
        """Spin until ``predicate()`` is true or ``timeout`` s passed; return its value."""
        deadline = time.monotonic() + timeout
        value = predicate()
        while not value and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            value = predicate()
        return value

    def spin_for(self, seconds):
        """Spin for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def close(self):
        """Destroy the nodes and shut the context down."""
        self.executor.shutdown(timeout_sec=1.0)
        for node in reversed(self.nodes):
            try:
                node.destroy_node()
            except Exception:  # noqa: B902 - already destroyed
                pass
        rclpy.try_shutdown(context=self.context)


class Probe(Node):
    """Stands in for the other side of the loop: records and publishes the loop topics."""

    def __init__(self, context, answer=None):
        """Subscribe to everything; ``answer(state_msg)`` -> command data, or None."""
        super().__init__('probe', context=context)
        self.states, self.commands, self.references, self.diag = [], [], [], []
        self.done, self.watchdog = [], []
        self.answer = answer
        self.command_pub = self.create_publisher(Float64MultiArray,
                                                 '/effort_controller/commands', stream_qos(10))
        self.state_pub = self.create_publisher(JointState, '/joint_states', stream_qos(10))
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(JointState, '/joint_states', self._on_state, stream_qos(10))
        self.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                 lambda m: self.commands.append(list(m.data)), stream_qos(10))
        self.create_subscription(JointState, '/reference', self.references.append,
                                 stream_qos(10))
        self.create_subscription(Float64MultiArray, '/controller/state', self.diag.append,
                                 stream_qos(10))
        self.create_subscription(Bool, '/arm_sim/done', lambda m: self.done.append(m.data),
                                 latched)
        self.create_subscription(Bool, '/arm_sim/watchdog',
                                 lambda m: self.watchdog.append(m.data), latched)

    def _on_state(self, msg):
        self.states.append(msg)
        if self.answer is not None:
            data = self.answer(msg)
            if data is not None:
                self.command(data)

    def command(self, data):
        """Publish a command with ``data``."""
        msg = Float64MultiArray()
        msg.data = [float(v) for v in data]
        self.command_pub.publish(msg)

    def state(self, k, position, velocity, dt_ns=1_000_000, names=('joint1', 'joint2')):
        """Publish a JointState for tick k."""
        msg = JointState()
        tick_to_stamp(k, dt_ns, msg.header.stamp)
        msg.name = list(names)
        msg.position = [float(v) for v in position]
        msg.velocity = [float(v) for v in velocity]
        self.state_pub.publish(msg)


def run_bringup(cwd, *args, timeout=180):
    """Run ``bringup ARGS`` from the source tree in ``cwd``; return (exit code, its output)."""
    repo = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=repo + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen([sys.executable, '-m', 'nnftsmc_ros.tools.bringup', *args],
                            env=env, cwd=str(cwd), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f'bringup {" ".join(args)} did not end in {timeout} s:\n{out}')
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, out
