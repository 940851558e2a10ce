"""In-process tests of the recorder node (private rclpy Context, no other process)."""

import time

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nnftsmc_ros.bags import BagError, BagReader
from nnftsmc_ros.nodes.recorder import Recorder
from nnftsmc_ros.ros.messages import import_message_class
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbag_test_utils import RosHarness, wait_for
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

pytestmark = pytest.mark.ros


ROS_HARNESS = RosHarness  # the conftest fixture ``ros`` spins in a thread


def make_recorder(ros, output, **params):
    """Create a recorder with parameters; spin it in the harness."""
    overrides = [Parameter('output', value=str(output))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(Recorder(context=ros.context, parameter_overrides=overrides))


def test_import_message_class():
    """Types resolve to classes; unknown ones give a clear ImportError."""
    assert import_message_class('sensor_msgs/msg/JointState') is JointState
    with pytest.raises(ImportError, match='nope_msgs'):
        import_message_class('nope_msgs/msg/Nope')
    with pytest.raises(ImportError, match='no message type'):
        import_message_class('std_msgs/msg/NoSuchType')


def test_records_listed_topics_and_later_ones(ros, tmp_path):
    """Listed topics are recorded; with topics empty, one that appears later is picked up."""
    pub_node = ros.add(Node('test_pub', context=ros.context))
    js_pub = pub_node.create_publisher(JointState, '/rec_inproc/joint_states', 100)
    out_listed = tmp_path / 'listed'
    out_all = tmp_path / 'all'
    listed = make_recorder(ros, out_listed, topics=['/rec_inproc/joint_states'],
                           discovery_period=0.1)
    everything = make_recorder(ros, out_all, discovery_period=0.1)
    assert wait_for(lambda: js_pub.get_subscription_count() >= 2, 10.0)
    for i in range(50):
        msg = JointState(name=['joint1', 'joint2'], position=[float(i), 0.0])
        msg.header.stamp.sec = i
        js_pub.publish(msg)
        time.sleep(0.002)
    # A topic that only appears now, with a transient-local (latched) offer.
    latched = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    late_pub = pub_node.create_publisher(Float64MultiArray, '/rec_inproc/late', latched)
    late_pub.publish(Float64MultiArray(data=[1.0, 2.0]))  # before the recorder subscribes
    assert wait_for(lambda: everything.stats()['written'].get('/rec_inproc/late', 0) == 1, 10.0)
    assert wait_for(lambda: listed.stats()['written']['/rec_inproc/joint_states'] == 50, 5.0)
    assert wait_for(
        lambda: everything.stats()['written'].get('/rec_inproc/joint_states') == 50, 5.0)
    assert '/rec_inproc/late' not in listed.stats()['written']
    listed.close()
    everything.close()
    with AnyReader([out_listed]) as reader:
        assert [c.topic for c in reader.connections] == ['/rec_inproc/joint_states']
        positions = [reader.deserialize(raw, c.msgtype).position[0]
                     for c, _, raw in reader.messages()]
    assert positions == [float(i) for i in range(50)]
    with AnyReader([out_all]) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert {'/rec_inproc/joint_states', '/rec_inproc/late'} <= set(topics)
        late_qos = topics['/rec_inproc/late'].ext.offered_qos_profiles[0]
        # DDS discovery carries reliability and durability (not the history depth)
        assert late_qos.durability.name == 'TRANSIENT_LOCAL'
        assert late_qos.reliability.name == 'RELIABLE'
        data = [list(reader.deserialize(raw, c.msgtype).data)
                for c, _, raw in reader.messages([topics['/rec_inproc/late']])]
    assert data == [[1.0, 2.0]]
    with open(out_listed / 'listed_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        stamps = [(m.log_time, m.publish_time, d.header.stamp.sec)
                  for _, _, m, d in reader.iter_decoded_messages()]
    assert [s[2] for s in stamps] == list(range(50))
    # publish time is the sender's stamp, log time the reception: both now-ish, ordered
    assert all(0 <= log - pub < 2 * 10**9 for log, pub, _ in stamps)


def test_unresolvable_type_warns_and_rest_records(ros, tmp_path):
    """A topic whose type cannot be resolved is skipped with a reason; others still record."""
    pub_node = ros.add(Node('test_pub2', context=ros.context))
    pub = pub_node.create_publisher(String, '/rec_inproc/chatter', 10)
    rec = make_recorder(ros, tmp_path / 'b', topics=['/rec_inproc/chatter', '/rec_inproc/x'],
                        discovery_period=0.1)
    assert rec.add_topic('/rec_inproc/x', ['nope_msgs/msg/Missing']) is False
    assert 'nope_msgs' in rec.stats()['failed_topics']['/rec_inproc/x']
    assert wait_for(lambda: pub.get_subscription_count() >= 1, 10.0)
    for k in range(5):
        pub.publish(String(data=f'hello {k}'))
    assert wait_for(lambda: rec.stats()['written'].get('/rec_inproc/chatter') == 5, 5.0)
    rec.destroy_node()  # shutdown of the node finalises the bag
    ros.nodes.remove(rec)
    assert (tmp_path / 'b' / 'metadata.yaml').exists()
    reader = BagReader(tmp_path / 'b')
    assert [m.topic for m in reader.messages()] == ['/rec_inproc/chatter'] * 5
    assert reader.report.ok


def test_bad_output_is_refused(ros, tmp_path):
    """An existing bag or an unwritable output raises BagError with the reason."""
    (tmp_path / 'exists').mkdir()
    (tmp_path / 'exists' / 'metadata.yaml').write_text('x')
    with pytest.raises(BagError, match='already exists'):
        Recorder(context=ros.context,
                 parameter_overrides=[Parameter('output', value=str(tmp_path / 'exists'))])
    (tmp_path / 'file').write_text('x')
    with pytest.raises(BagError, match='cannot create'):
        Recorder(context=ros.context,
                 parameter_overrides=[Parameter('output', value=str(tmp_path / 'file' / 'b'))])


def test_split_by_duration(ros, tmp_path):
    """max_bag_duration splits the recording into several files read back as one bag."""
    pub_node = ros.add(Node('test_pub3', context=ros.context))
    pub = pub_node.create_publisher(String, '/rec_inproc/split', 100)
    out = tmp_path / 'split'
    rec = make_recorder(ros, out, topics=['/rec_inproc/split'], discovery_period=0.1,
                        max_bag_duration=0.15)
    assert wait_for(lambda: pub.get_subscription_count() >= 1, 10.0)
    for k in range(60):
        pub.publish(String(data=str(k)))
        time.sleep(0.01)
    assert wait_for(lambda: rec.stats()['written'].get('/rec_inproc/split') == 60, 5.0)
    info = rec.close()
    assert len(info['relative_file_paths']) >= 3
    assert sum(f['message_count'] for f in info['files']) == 60
    with AnyReader([out]) as reader:
        data = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
    assert data == [str(k) for k in range(60)]


def test_diagnostics_report_counters_and_disk_errors(ros, tmp_path):
    """The recorder's /diagnostics: OK with counts, then ERROR with true counts on disk errors."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nnftsmc_ros.names import DIAGNOSTICS_TOPIC
    from nnftsmc_ros.ros.diagnostics import status_dict
    seen = []
    probe = ros.add(Node('diag_probe', context=ros.context))
    probe.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                              lambda m: seen.extend(s for s in m.status
                                                    if s.name == 'recorder'), 10)
    pub_node = ros.add(Node('diag_pub', context=ros.context))
    pub = pub_node.create_publisher(String, '/rec_inproc/diag', 10)
    rec = make_recorder(ros, tmp_path / 'd', topics=['/rec_inproc/diag'], discovery_period=0.1)
    assert wait_for(lambda: pub.get_subscription_count() >= 1, 10.0)
    for k in range(3):
        pub.publish(String(data=f'x{k}'))
    assert wait_for(lambda: rec.stats()['written'].get('/rec_inproc/diag') == 3, 5.0)
    assert wait_for(lambda: any(status_dict(s)[2].get('messages recorded') == '3'
                                for s in seen), 5.0)
    level, _, values = status_dict(seen[-1])
    assert level == 'OK' and values['disk errors'] == '0'

    def broken(*_args, **_kwargs):
        raise OSError(28, 'No space left on device')

    rec._writer._writer.flush = broken  # the next flush fails as on a full disk
    rec._writer._retry_period = 3600.0
    pub.publish(String(data='lost'))
    assert wait_for(lambda: rec.stats()['disk']['disk_errors'] >= 1, 5.0)
    pub.publish(String(data='dropped'))
    assert wait_for(lambda: rec.stats()['disk']['dropped'] == 1, 5.0)
    assert wait_for(lambda: status_dict(seen[-1])[0] == 'ERROR', 5.0)
    level, message, values = status_dict(seen[-1])
    assert 'disk failing' in message and values['lost'] == '1' and values['dropped'] == '1'
    assert values['messages recorded'] == '3'  # the bag holds 3: the truth, not 5
