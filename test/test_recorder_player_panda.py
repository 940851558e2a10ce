"""
Recorder and player on a Panda run over ROS (issue 22): 7 joints in URDF order, bit for bit.

A 1 s lockstep run of Panda (arm_sim and controller processes) is recorded by the recorder
node (``run_ros_episode`` with a bag); ``rosbags`` (an independent reader) finds 7 joints
per JointState and 7 torques per command; the player node replays the bag under
``/replay`` and the replayed JointStates carry Panda's joint names in URDF order with the
recorded values exactly.
"""

from pathlib import Path

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.harness.procs import stop_popens
from nnftsmc_ros.harness.ros_runner import run_ros_episode
import numpy as np
import pytest
from scenario_files import short_scenario
from test_parameter_guard import start

pytestmark = pytest.mark.processes

TOPICS = ['/joint_states', '/effort_controller/commands']


def _read_with_rosbags(bag):
    """Return {topic: [(log time, message)]} of the bag, decoded by rosbags."""
    from rosbags.highlevel import AnyReader
    out = {}
    with AnyReader([Path(bag)]) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def test_panda_run_recorded_and_replayed(ros, tmp_path):
    path = short_scenario(tmp_path, 'panda_default', 1.0)
    names = list(load_scenario(path).robot.joint_names)
    assert names == [f'panda_joint{i}' for i in range(1, 8)]
    bag = str(tmp_path / 'panda_bag')
    ep = run_ros_episode(path, 'nnftsmc', timeout=180.0, workdir=str(tmp_path / 'run'),
                         bag_output=bag, bag_topics=TOPICS)
    assert ep.q.shape == (1000, 7)
    # The independent reader: 7 joints per state, in URDF order; 7 torques per command.
    recorded = _read_with_rosbags(bag)
    states = [m for _, m in recorded['/joint_states']]
    commands = [m for _, m in recorded['/effort_controller/commands']]
    assert len(states) == len(commands) == 1001  # ticks 0 ... 1000
    assert all(list(m.name) == names and len(m.position) == len(m.velocity) == 7
               for m in states)
    assert all(len(m.data) == 7 for m in commands)
    by_stamp = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in states}
    q = np.array([by_stamp[k].position for k in sorted(by_stamp)])
    assert np.array_equal(q[:1000], ep.q)  # the bag holds the run's states exactly
    # Replayed by the player under /replay: the same names and values.
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    tap = ros.add(Node('h10ros_replay_tap', context=ros.context))
    replayed = []
    tap.create_subscription(JointState, '/replay/joint_states', replayed.append,
                            QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    log = str(tmp_path / 'player.log')
    player = start('player', '-p', f'bag:={bag}', '-p', 'namespace:=/replay',
                   '-p', 'delay:=2.0', '-p', 'qos_depth:=1000', log=log)
    try:
        done = ros.spin_until(lambda: player.poll() is not None, timeout=180.0)
        ros.spin_for(1.0)
    finally:
        stop_popens([player], grace=5.0)
    text = open(log, encoding='utf-8', errors='replace').read()
    assert done and player.returncode == 0, text[-3000:]
    assert len(replayed) == len(states), (len(replayed), len(states), text[-2000:])
    for got, want in zip(replayed, states):
        assert list(got.name) == names
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == \
            (want.header.stamp.sec, want.header.stamp.nanosec)
        for field in ('position', 'velocity', 'effort'):
            assert np.array_equal(np.asarray(getattr(got, field)),
                                  np.asarray(getattr(want, field))), field
