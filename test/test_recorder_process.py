"""The recorder as its own process: SIGINT, SIGTERM and SIGKILL, zero loss at 1 kHz."""

import signal

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nnftsmc_ros import bags as bag
import pytest
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbag_test_utils import (publish_at_rate, RosHarness, run_node_to_exit,
                               start_node_process, stop_process, wait_for)
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.processes

TOPIC = '/rec_proc/joint_states'
RATE_HZ = 1000.0


ROS_HARNESS = RosHarness  # the conftest fixture ``ros`` spins in a thread


def payloads(n):
    """Return n serialized JointStates, position[0] = index."""
    out = []
    for i in range(n):
        msg = JointState(name=['joint1', 'joint2'], position=[float(i), 0.0],
                         velocity=[0.0, 0.0], effort=[0.0, 0.0])
        msg.header.stamp.sec = i // 1000
        msg.header.stamp.nanosec = (i % 1000) * 1000000
        out.append(serialize_message(msg))
    return out


def live_count(path):
    """Count the messages readable now from a bag being written (0 if none yet)."""
    try:
        return sum(1 for m in bag.BagReader(path).messages() if m.topic == TOPIC)
    except bag.BagError:
        return 0


def connected_publisher(ros, node_name, proc):
    """Return a reliable TOPIC publisher (depth 1000) once the recorder ``proc`` subscribed."""
    node = ros.add(Node(node_name, context=ros.context))
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(JointState, TOPIC, qos)
    assert wait_for(lambda: pub.get_subscription_count() >= 1 or proc.poll() is not None, 20.0)
    return pub


def record_run(ros, tmp_path, name, seconds, stop_signal, extra=None):
    """Record TOPIC at 1 kHz for ``seconds`` with a recorder process; stop it with a signal."""
    out = tmp_path / name
    params = {'output': str(out), 'topics': f'[{TOPIC}]', 'discovery_period': 0.1}
    params.update(extra or {})
    proc, log = start_node_process('nnftsmc_ros.nodes.recorder', params, tmp_path / 'rec.log')
    try:
        pub = connected_publisher(ros, f'pub_{name}', proc)
        assert proc.poll() is None, (tmp_path / 'rec.log').read_text()
        n = int(seconds * RATE_HZ)
        sent, rate = publish_at_rate(pub, payloads(n), RATE_HZ)
        assert sent == n and rate > 0.9 * RATE_HZ, rate
        # Everything reaches the file within a flush period (<= 0.5 s) while still running.
        assert wait_for(lambda: live_count(out) == n, 10.0, period=0.1), live_count(out)
        code = stop_process(proc, stop_signal)
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
    return out, n, code, (tmp_path / 'rec.log').read_text()


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM])
def test_signal_finalises_bag_zero_loss_at_1khz(ros, tmp_path, stop_signal):
    """2 s at 1 kHz: every message is in the bag; SIGINT/SIGTERM end with a complete bag."""
    out, n, code, log = record_run(ros, tmp_path, 'sig', 2.0, stop_signal)
    assert code == 0, log
    assert 'bag finalised' in log
    meta = bag.BagReader(out).metadata
    assert meta is not None and meta['message_count'] == n
    with AnyReader([out]) as reader:
        positions = [reader.deserialize(raw, c.msgtype).position[0]
                     for c, _, raw in reader.messages()]
    assert positions == [float(i) for i in range(n)]
    with open(out / 'sig_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_summary().statistics.message_count == n
        first = next(reader.iter_decoded_messages())
        assert first[0].name == 'sensor_msgs/msg/JointState'
        assert first[1].metadata['topic_type_hash'] == bag.type_hash(
            'sensor_msgs/msg/JointState')


def test_sigkill_leaves_readable_chunks(ros, tmp_path):
    """SIGKILL: no footer, no metadata.yaml, yet every message flushed before it is readable."""
    out, n, code, log = record_run(ros, tmp_path, 'killed', 1.5, signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert not (out / 'metadata.yaml').exists()
    reader = bag.BagReader(out)
    got = [m for m in reader.messages() if m.topic == TOPIC]
    assert len(got) == n
    assert reader.report.truncated_files, reader.report.summary()
    info = bag.reindex(out)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts[TOPIC] == n
    bag.repair(out, tmp_path / 'repaired')
    with AnyReader([tmp_path / 'repaired']) as any_reader:
        assert sum(1 for c, _, _ in any_reader.messages() if c.topic == TOPIC) == n


def test_existing_output_exits_with_clear_error(tmp_path):
    """An existing bag: the recorder process exits 1 and says why."""
    out = tmp_path / 'exists'
    out.mkdir()
    (out / 'metadata.yaml').write_text('x')
    code, text = run_node_to_exit('nnftsmc_ros.nodes.recorder', {'output': str(out)},
                                  tmp_path / 'rec.log', timeout=20.0)
    assert code == 1
    assert 'already exists' in text
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml']


def test_double_sigint_still_finalises(ros, tmp_path):
    """Two SIGINTs in a row (an impatient Ctrl-C): exit 0, footer and metadata.yaml written."""
    out = tmp_path / 'twice'
    params = {'output': str(out), 'topics': f'[{TOPIC}]', 'discovery_period': 0.1}
    proc, log = start_node_process('nnftsmc_ros.nodes.recorder', params, tmp_path / 'rec.log')
    try:
        pub = connected_publisher(ros, 'pub_twice', proc)
        n = 500
        sent, _ = publish_at_rate(pub, payloads(n), RATE_HZ)
        assert wait_for(lambda: live_count(out) == n, 10.0, period=0.1)
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGINT)
        code = stop_process(proc, signal.SIGINT, timeout=15.0)
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
    text = (tmp_path / 'rec.log').read_text()
    assert code == 0, text
    assert 'Traceback' not in text
    reader = bag.BagReader(out)
    assert reader.metadata is not None and reader.metadata['message_count'] == n
    assert sum(1 for _ in reader.messages()) == n and reader.report.ok
    with AnyReader([out]) as any_reader:  # a finished MCAP (footer) with metadata.yaml
        assert sum(1 for _ in any_reader.messages()) == n


def test_early_sigint_exits_0_without_traceback(tmp_path):
    """
    SIGINT while the recorder is still importing: exit 0, no traceback, no bag.

    Started as a user starts it (the built ``recorder``, which holds the stop signals from
    the interpreter's first instruction on), not ``python -m``: there a signal that comes
    during Python's own start (``site``), before ``nodes/__init__`` defers it, is Python's,
    and 0.3 s is within that start on a loaded machine.
    """
    import time
    out = tmp_path / 'early'
    proc, log = start_node_process('nnftsmc_ros.nodes.recorder', {'output': str(out)},
                                   tmp_path / 'rec.log', installed=True)
    try:
        time.sleep(0.3)
        code = stop_process(proc, signal.SIGINT, timeout=20.0)
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
    text = (tmp_path / 'rec.log').read_text()
    assert code == 0, text
    assert 'Traceback' not in text


@pytest.fixture
def tiny_disk(tmp_path):
    """Mount a 400 KiB tmpfs (root only: skipped with the reason elsewhere); unmount after."""
    import os
    import subprocess
    mount = tmp_path / 'disk'
    mount.mkdir()
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    made = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=400k', 'tmpfs', str(mount)],
                          capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {made.stderr.strip()}')
    try:
        yield mount
    finally:
        subprocess.run(['umount', '-l', str(mount)], capture_output=True)


def test_disk_full_reports_true_counts(ros, tmp_path, tiny_disk):
    """A full disk at 1 kHz: the recorder keeps running, says what the bag holds, exits 1."""
    import re
    out = tiny_disk / 'bag'
    params = {'output': str(out), 'topics': f'[{TOPIC}]', 'discovery_period': 0.1,
              'compression': 'none'}
    proc, log = start_node_process('nnftsmc_ros.nodes.recorder', params, tmp_path / 'rec.log')
    try:
        pub = connected_publisher(ros, 'pub_full', proc)
        n = 5000  # about 900 KB of messages for a 400 KiB disk
        publish_at_rate(pub, payloads(n), RATE_HZ)
        assert proc.poll() is None  # still running on a full disk
        code = stop_process(proc, signal.SIGINT, timeout=15.0)
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
    text = (tmp_path / 'rec.log').read_text()
    assert code == 1, text
    assert 'Traceback' not in text
    held = sum(1 for m in bag.BagReader(out).messages() if m.topic == TOPIC)
    assert 0 < held < n
    recorded = int(re.search(r'(\d+) messages recorded', text).group(1))
    assert recorded == held, text[-1500:]
    lost = re.search(r'(\d+) messages lost, (\d+) dropped', text)
    assert lost and held + int(lost.group(1)) + int(lost.group(2)) <= n


def test_player_exits_1_when_nothing_can_be_played(tmp_path):
    """A bag that holds only garbage: the player exits 1 with a clear line, no traceback."""
    path = tmp_path / 'broken'
    path.mkdir()
    (path / 'broken_0.mcap').write_bytes(b'\x89MCAP0\r\n' + bytes(range(256)) * 4)
    (path / 'metadata.yaml').write_text('rosbag2_bagfile_information: 5')
    code, text = run_node_to_exit('nnftsmc_ros.nodes.player', {'bag': str(path)},
                                  tmp_path / 'play.log')
    assert code == 1, text
    assert 'Traceback' not in text
    assert 'played 0 messages' in text
