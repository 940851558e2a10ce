"""
Bags of runs over ROS: complete from tick 0 (arm_sim's start gate), finalised at the end.

Each test stops every process it started, also when it fails (``run_ros_episode`` does).
"""

import collections
from pathlib import Path

from nnftsmc_ros.arm.start_gate import parse_start_gate
from nnftsmc_ros.bags import BagReader
from nnftsmc_ros.harness.ros_runner import bag_plan, run_ros_episode
import pytest
from rclpy.serialization import deserialize_message
from ros_graph_test_utils import write_scenario
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.processes

LOOP = ('/joint_states', '/effort_controller/commands', '/reference', '/controller/state',
        '/clock')


def test_parse_start_gate():
    """Entries TOPIC:N, TOPIC@NODE and TOPIC parse; malformed ones are refused."""
    gate = parse_start_gate(['/joint_states:2', '/reference@recorder', '/clock', ''])
    assert gate == [('/joint_states:2', '/joint_states', 2, None),
                    ('/reference@recorder', '/reference', 1, 'recorder'),
                    ('/clock', '/clock', 1, None)]
    for bad in ('/joint_states:x', '/joint_states:0', 'joint_states:1', '/a@', ':2'):
        with pytest.raises(ValueError, match='start_requires_subscribers'):
            parse_start_gate([bad])


def test_bag_plan_follows_the_controller_params():
    """The gate holds only topics this run publishes; the recording list all graph topics."""
    topics, gated = bag_plan({})
    assert '/ddpg/actor_weights' in topics and '/arm_sim/done' in topics
    assert gated == ['/joint_states', '/clock', '/effort_controller/commands', '/reference',
                     '/controller/state']
    _, gated = bag_plan({'publish_reference': False, 'learn_online': True})
    assert '/reference' not in gated and '/ddpg/transitions' in gated
    topics, gated = bag_plan({}, ['joint_states', '/reference'])
    assert topics == ['/joint_states', '/reference'] and gated == topics


def test_run_ros_episode_bag_is_complete_from_tick_0(tmp_path):
    """A 0.5 s run's bag holds one /joint_states, command and /reference per tick (0..500)."""
    path = write_scenario(tmp_path / 'short.yaml', 0.5)
    bag = tmp_path / 'bags' / 'run1'
    ep = run_ros_episode(path, 'nnftsmc', timeout=90.0, workdir=str(tmp_path / 'work'),
                         bag_output=str(bag))
    assert ep.extra['bag'] == str(bag)
    assert (bag / 'metadata.yaml').is_file()
    ticks = len(ep.t) + 1  # states 0..N: the final state (tick N) is answered too
    assert ticks == 501
    sim, ctl = ep.extra['sim_counters'], ep.extra['controller_counters']
    assert sim['republished'] == 0 and ctl['repeated'] == 0, (sim, ctl)

    # The bag core.
    counts = collections.Counter()
    stamps = []
    for m in BagReader(str(bag)).messages():
        counts[m.topic] += 1
        if m.topic == '/joint_states':
            msg = deserialize_message(m.data, JointState)
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    for topic in LOOP:
        assert counts[topic] == ticks, (topic, dict(counts))
    assert stamps == [k * 1_000_000 for k in range(ticks)]
    assert counts['/arm_sim/done'] >= 1

    # rosbags (an independent reader).
    with AnyReader([bag]) as reader:
        by_topic = collections.Counter(c.topic for c, _, _ in reader.messages())
        first = next(reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                     if c.topic == '/reference')
    for topic in LOOP:
        assert by_topic[topic] == ticks, (topic, dict(by_topic))
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (0, 0)


def test_run_ros_episode_refuses_an_existing_bag(tmp_path):
    """A non-empty bag_output is refused before anything starts."""
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'x').write_text('x')
    with pytest.raises(FileExistsError, match='not empty'):
        run_ros_episode(write_scenario(tmp_path / 's.yaml', 0.1), 'tsmc', bag_output=str(bag))
    assert Path(bag / 'x').read_text() == 'x'


def test_start_gate_holds_tick_0_until_met(tmp_path):
    """With /joint_states:2 the sim waits for a second subscription; then starts at tick 0."""
    from nnftsmc_ros.nodes.arm_sim import ArmSim
    from rclpy.parameter import Parameter
    from ros_graph_test_utils import Probe, Ros
    ros = Ros()
    try:
        params = [Parameter('scenario_file', value=write_scenario(tmp_path / 's.yaml', 0.1)),
                  Parameter('start_requires_subscribers', value=['/joint_states:2']),
                  Parameter('start_gate_settle', value=0.1)]
        sim = ros.add(ArmSim(context=ros.context, parameter_overrides=params))
        probe = ros.add(Probe(ros.context, answer=lambda msg: [0.0, 0.0]))
        ros.spin_for(1.0)
        assert not sim.core.running and probe.states == []
        assert sim.gate_missing() == ['/joint_states:2']
        extra = ros.add(Probe(ros.context))  # a second /joint_states subscription
        assert ros.spin_until(lambda: sim.done, timeout=10.0)
        assert ros.spin_until(lambda: len(probe.states) == len(extra.states) == 101, 5.0)
        k0 = probe.states[0].header.stamp
        assert (k0.sec, k0.nanosec) == (0, 0) and len(probe.states) == 101
        assert len(extra.states) == 101 and sim.counters['republished'] == 0
    finally:
        ros.close()
