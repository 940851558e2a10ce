"""
Issue 24 cases 1, 3, 8 and 10, from the outside: a peer on the domain against node processes.

1. poisoned transition rows (unsigned) move no published actor;
3. a replayed genuine weight message of an older trainer run starts no controller;
8. 20,000 empty batches with distinct actor ids leave a bounded table, a small status and the
   trainer's timer rate;
10. a forged latched ``/arm_sim/done`` stops no controller before the scenario's end time.
"""

import json
import os
import signal
import subprocess
import sys
import time

from nnftsmc_ros.harness.launch import ros_environment
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
import numpy as np
import pytest
from rclpy.node import Node
import yaml

pytestmark = pytest.mark.processes

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def start(module, name, tmp_path, params):
    """Start ``python -m module`` with a params file for node ``name``; return the Popen."""
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump({name: {'ros__parameters': params}}))
    with open(tmp_path / f'{name}.log', 'wb') as log:
        return subprocess.Popen(
            [sys.executable, '-m', module, '--ros-args', '--params-file', str(path)],
            stdout=log, stderr=subprocess.STDOUT, env=ros_environment({'PYTHONPATH': ROOT}),
            start_new_session=True)


def stop(proc):
    """Kill a process group started by :func:`start` (if still running)."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def log_tail(tmp_path, name):
    """Return the last 2,000 characters of a node's log."""
    return (tmp_path / f'{name}.log').read_text(errors='replace')[-2000:]


def test_poisoned_unsigned_rows_move_no_published_actor(tmp_path):
    """Case 1: 12 s of poisoned rows at 20 Hz in 1,000-row batches: no new version published."""
    from nnftsmc_ros.harness.poison_probe import run_probe
    result = run_probe(seconds=12.0, signed=False, guard='bc', workdir=str(tmp_path),
                       mixed=False)
    assert result['sent']['unsigned'] >= 100, result
    assert result['versions_published'] == 0, result  # main: new versions within seconds
    assert result['gate_accepted_after_first'] == 0, result
    assert max(result['compensation_change_nm']) == 0.0, result
    assert result['trainer_transitions'] == 0, result
    assert result['trainer_refused']['unsigned'] >= 0.9 * result['sent']['unsigned'], result


def _weights_msg(weights, key, epoch):
    from nnftsmc_ros.ros.messages import weights_to_msg
    return weights_to_msg(weights, key=key, trainer_id='trainer', epoch=epoch)


def test_replayed_old_genuine_weights_start_no_controller(ros, tmp_path):
    """
    Case 3: a learn_online controller with no trainer alive takes no old genuine message.

    The message is signed with the key as a trainer run signs it, then held back longer than
    the controller's weights_max_age (a bag replayed later); the controller answers no state
    (no command publisher).  A message signed now (a trainer alive) then starts it.
    """
    from nnftsmc_ros.learning.weights_auth import generate_key, load_key
    from nnftsmc_ros.names import COMMANDS_NAME, WEIGHTS_TOPIC
    from nnftsmc_ros.ros.qos import latched_qos
    from std_msgs.msg import Float64MultiArray
    key_file = generate_key(str(tmp_path / 'weights.key'))
    key = load_key(key_file)
    shipped, _ = load_checkpoint(default_checkpoint_path())
    old = _weights_msg(shipped, key, epoch=1)  # recorded from an older trainer run
    signed_at = time.monotonic()
    proc = start('nnftsmc_ros.nodes.controller', 'controller', tmp_path, {
        'control_law': 'ddpg_nnftsmc', 'checkpoint': default_checkpoint_path(),
        'learn_online': True, 'weights_key_file': key_file, 'weights_max_age': 3.0})
    try:
        node = ros.add(Node('replayer', context=ros.context))
        pub = node.create_publisher(Float64MultiArray, WEIGHTS_TOPIC, latched_qos())
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=60.0), (
            log_tail(tmp_path, 'controller'))
        ros.spin_for(max(0.0, signed_at + 4.0 - time.monotonic()))  # older than 3 s now
        pub.publish(old)
        ros.spin_for(4.0)
        assert node.count_publishers(COMMANDS_NAME) == 0, log_tail(tmp_path, 'controller')
        assert 'expired' in log_tail(tmp_path, 'controller')
        pub.publish(_weights_msg(shipped, key, epoch=2))  # a trainer alive now
        assert ros.spin_until(lambda: node.count_publishers(COMMANDS_NAME) == 1,
                              timeout=20.0), log_tail(tmp_path, 'controller')
        assert proc.poll() is None
    finally:
        stop(proc)


#: Empty batches of the flood of case 8 (the issue's 20,000 take ~5 min on 2 loaded cores:
#: ``NNFTSMC_FLOOD_BATCHES=20000`` runs them).
FLOOD = int(os.environ.get('NNFTSMC_FLOOD_BATCHES', '2000'))


def test_many_actor_ids_leave_bounded_bookkeeping(ros, tmp_path):
    """
    Case 8: empty batches with distinct actor ids (unsigned, taken), 2,000 against a table of 64.

    The table holds at most max_actors, the status stays small and the timer rate holds.
    """
    from nnftsmc_ros.learning.live import pack_transitions
    from nnftsmc_ros.names import TRANSITIONS_TOPIC
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
    proc = start('nnftsmc_ros.nodes.trainer', 'trainer', tmp_path, {
        'weights_key_file': '', 'transitions_allow_unsigned': True, 'max_actors': 64})
    try:
        node = ros.add(Node('flooder', context=ros.context))
        status = []
        node.create_subscription(String, '/trainer/status',
                                 lambda m: status.append((time.monotonic(), len(m.data),
                                                          json.loads(m.data))), 10)
        pub = node.create_publisher(Float64MultiArray, TRANSITIONS_TOPIC,
                                    QoSProfile(depth=1000,
                                               reliability=ReliabilityPolicy.RELIABLE))
        assert ros.spin_until(lambda: status and pub.get_subscription_count(), timeout=60.0), (
            log_tail(tmp_path, 'trainer'))
        ros.spin_for(1.0)
        n0, t0 = len(status), time.monotonic()
        ros.spin_for(3.0)
        before = (len(status) - n0) / (time.monotonic() - t0)
        msg = Float64MultiArray()
        t_flood = time.monotonic()
        for i in range(FLOOD):
            data, dims = pack_transitions(np.zeros((0, 24)), f'attacker{i}', 0, 's')
            msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c)
                              for a, b, c in dims]
            pub.publish(msg)
            if i % 200 == 199:  # in the trainer's reader before more (its depth is 1,000)
                pub.wait_for_all_acked(Duration(seconds=5))
                ros.spin_for(0.01)
        assert ros.spin_until(lambda: status[-1][2]['accepted'] >= 0.75 * FLOOD,
                              timeout=120.0), (
            status[-1][2]['accepted'], log_tail(tmp_path, 'trainer'))
        flood_s = time.monotonic() - t_flood
        ros.spin_for(1.0)
        n1, t1 = len(status), time.monotonic()
        ros.spin_for(3.0)
        after = (len(status) - n1) / (time.monotonic() - t1)
        size, last = status[-1][1], status[-1][2]
        facts = (len(last['actors']), last.get('actors_tracked'), size, before, after, flood_s)
        assert len(last['actors']) <= 64 and last.get('actors_tracked', 1e9) <= 64, facts
        assert size < 20000, facts  # main, 20,000 ids: 5.6 MB
        assert after >= 0.3 * before, facts  # main, 20,000 ids: 20/s -> 0.8/s
        assert proc.poll() is None
    finally:
        stop(proc)


def test_forged_done_stops_no_controller_before_the_end(ros, tmp_path):
    """
    Case 10: a forged latched done=true does not stop an exit_on_done controller early.

    The controller runs on; it stops once it has answered the scenario's final tick.
    """
    from nnftsmc_ros.names import COMMANDS_NAME, JOINT_STATES_NAME
    from nnftsmc_ros.ros.messages import tick_to_stamp
    from nnftsmc_ros.ros.qos import latched_qos, stream_qos
    from ros_graph_test_utils import write_scenario
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Float64MultiArray
    scenario = write_scenario(tmp_path / 'short.yaml', duration=0.05)  # ticks 0..50
    proc = start('nnftsmc_ros.nodes.controller', 'controller', tmp_path, {
        'control_law': 'nnftsmc', 'scenario_file': scenario, 'exit_on_done': True})
    try:
        node = ros.add(Node('forger', context=ros.context))
        done_pub = node.create_publisher(Bool, '/arm_sim/done', latched_qos())
        state_pub = node.create_publisher(JointState, JOINT_STATES_NAME, stream_qos(10))
        commands = []
        node.create_subscription(Float64MultiArray, COMMANDS_NAME, commands.append,
                                 stream_qos(10))
        assert ros.spin_until(lambda: done_pub.get_subscription_count() >= 1 and
                              state_pub.get_subscription_count() >= 1, timeout=60.0), (
            log_tail(tmp_path, 'controller'))
        forged = Bool()
        forged.data = True
        done_pub.publish(forged)
        ros.spin_for(6.0)  # main: the controller exits 2.5 s after
        assert proc.poll() is None, log_tail(tmp_path, 'controller')
        assert ros.spin_until(lambda: node.count_publishers(COMMANDS_NAME) >= 1, timeout=10.0)
        msg = JointState()
        msg.name = ['joint1', 'joint2']
        for k in range(51):
            tick_to_stamp(k, 1_000_000, msg.header.stamp)
            msg.position, msg.velocity = [0.0, 0.0], [0.0, 0.0]
            state_pub.publish(msg)
            assert ros.spin_until(lambda: len(commands) >= k + 1, timeout=10.0), (
                k, log_tail(tmp_path, 'controller'))
        deadline = time.monotonic() + 20.0
        while proc.poll() is None and time.monotonic() < deadline:
            ros.spin_for(0.1)
        assert proc.poll() == 0, log_tail(tmp_path, 'controller')  # ended at the end tick
    finally:
        stop(proc)
