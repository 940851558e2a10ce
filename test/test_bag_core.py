"""Tests of nnftsmc_ros.bags against independent readers (rosbags, mcap-ros2-support)."""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import textwrap
from types import SimpleNamespace

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nnftsmc_ros import bags as bag
from nnftsmc_ros.bags.schema import parse_qos
from nnftsmc_ros.tools import bag as bag_tool
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
import yaml

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
FMA = 'std_msgs/msg/Float64MultiArray'
CLOCK = 'rosgraph_msgs/msg/Clock'


def joint_state(i):
    """Return CDR bytes of a JointState whose stamp is i ms and position [i, -i] rad."""
    t = TS.types
    msg = t[JS](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=i // 1000, nanosec=(i % 1000) * 10**6),
            frame_id=''),
        name=['joint1', 'joint2'], position=np.array([float(i), -float(i)]),
        velocity=np.array([0.5, 0.25]), effort=np.array([1.0, 2.0]))
    return bytes(TS.serialize_cdr(msg, JS))


def command(i):
    """Return CDR bytes of a Float64MultiArray [i, 2 i] N m."""
    t = TS.types
    msg = t[FMA](layout=t['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
                 data=np.array([float(i), 2.0 * i]))
    return bytes(TS.serialize_cdr(msg, FMA))


def clock(i):
    """Return CDR bytes of a Clock at i ms."""
    t = TS.types
    stamp = t['builtin_interfaces/msg/Time'](sec=i // 1000, nanosec=(i % 1000) * 10**6)
    msg = t[CLOCK](clock=stamp)
    return bytes(TS.serialize_cdr(msg, CLOCK))


T0 = 1_700_000_000 * 10**9


def write_sample(path, n=300, **kwargs):
    """Write n ticks of 1 ms on three topics; return the writer's metadata."""
    with bag.BagWriter(path, **kwargs) as writer:
        writer.add_topic('/joint_states', JS, [bag.default_qos(depth=100)])
        writer.add_topic('/effort_controller/commands', FMA, [bag.default_qos()])
        writer.add_topic('/clock', CLOCK, [bag.default_qos(reliability='best_effort')])
        for i in range(n):
            t = T0 + i * 10**6
            writer.write('/clock', clock(i), t, t - 10)
            writer.write('/joint_states', joint_state(i), t + 1000, t + 500)
            writer.write('/effort_controller/commands', command(i), t + 2000, t + 1500)
    return writer.information()


def test_schema_has_dependencies_once():
    """The JointState schema holds Header and Time, each once, after a separator line."""
    text = bag.resolve_schema(JS)
    assert text.count('=' * 80 + '\nMSG: std_msgs/Header\n') == 1
    assert text.count('=' * 80 + '\nMSG: builtin_interfaces/Time\n') == 1
    assert text.index('MSG: std_msgs/Header') < text.index('MSG: builtin_interfaces/Time')
    assert 'float64[] position' in text.split('=' * 80)[0]
    # pkg/Type and pkg/msg/Type name the same type
    assert bag.resolve_schema('sensor_msgs/JointState') == text


@pytest.mark.parametrize('type_name', [JS, FMA, CLOCK, 'geometry_msgs/msg/PoseStamped',
                                       'std_msgs/msg/String'])
def test_type_hash_matches_rosbags(type_name):
    """Our RIHS01 hash (from the generated type description) equals rosbags' computation."""
    ours = bag.type_hash(type_name)
    assert ours.startswith('RIHS01_') and len(ours) == 7 + 64
    assert ours == TS.hash_rihs01(type_name)


def test_unknown_type_clear_error(tmp_path):
    """An unknown type fails with the type's name; the bag keeps recording other topics."""
    with pytest.raises(bag.SchemaError, match='nope_msgs/msg/Missing'):
        bag.resolve_schema('nope_msgs/msg/Missing')
    with pytest.raises(bag.SchemaError, match='not of the form'):
        bag.resolve_schema('JointState')
    path = tmp_path / 'b'
    with bag.BagWriter(path) as writer:
        writer.add_topic('/joint_states', JS)
        writer.write('/joint_states', joint_state(0), T0)
        with pytest.raises(bag.SchemaError, match='nope_msgs/msg/Missing'):
            writer.add_topic('/other', 'nope_msgs/msg/Missing')
        with pytest.raises(bag.BagError, match='not declared'):
            writer.write('/other', b'\x00\x01\x00\x00', T0)
        writer.write('/joint_states', joint_state(1), T0 + 1)
    with AnyReader([path]) as reader:
        assert [c.topic for c in reader.connections] == ['/joint_states']
        assert sum(1 for _ in reader.messages()) == 2


def test_round_trip_rosbags_reader(tmp_path):
    """A bag we write is read by rosbags' AnyReader: topics, types, hashes, QoS, values."""
    path = tmp_path / 'run'
    info = write_sample(path, n=300)
    assert info['message_count'] == 900
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == ['run_0.mcap']
    assert meta['files'][0]['message_count'] == 900
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0 - 0
    assert meta['duration']['nanoseconds'] == 299 * 10**6 + 2000
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/joint_states': 300, '/effort_controller/commands': 300, '/clock': 300}
    with AnyReader([path]) as reader:
        types = {c.topic: (c.msgtype, c.digest) for c in reader.connections}
        assert types['/joint_states'] == (JS, TS.hash_rihs01(JS))
        assert types['/clock'] == (CLOCK, TS.hash_rihs01(CLOCK))
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert qos['/joint_states'].depth == 100
        assert qos['/clock'].reliability.name == 'BEST_EFFORT'
        seen = {'/joint_states': 0, '/effort_controller/commands': 0, '/clock': 0}
        last = 0
        for connection, timestamp, raw in reader.messages():
            assert timestamp >= last
            last = timestamp
            msg = reader.deserialize(raw, connection.msgtype)
            i = seen[connection.topic]
            if connection.topic == '/joint_states':
                assert list(msg.position) == [float(i), -float(i)]
                assert list(msg.name) == ['joint1', 'joint2']
                assert timestamp == T0 + i * 10**6 + 1000
            elif connection.topic == '/effort_controller/commands':
                assert list(msg.data) == [float(i), 2.0 * i]
            else:
                assert msg.clock.sec * 10**9 + msg.clock.nanosec == i * 10**6
            seen[connection.topic] += 1
        assert seen == counts


def test_round_trip_mcap_ros2_decoder(tmp_path):
    """The same bag decodes with mcap-ros2-support; profile, encodings, metadata as rosbag2."""
    path = tmp_path / 'run'
    write_sample(path, n=200, compression='zstd', chunk_size=4096)
    with open(path / 'run_0.mcap', 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == 600
        assert len(summary.chunk_indexes) > 1
        assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {s.name for s in summary.schemas.values()} == {JS, FMA, CLOCK}
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
            assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['history'] == \
                'keep_last'
        n = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=['/joint_states']):
            assert schema.name == JS
            assert list(decoded.position) == [float(n), -float(n)]
            assert message.log_time == T0 + n * 10**6 + 1000
            assert message.publish_time == T0 + n * 10**6 + 500
            n += 1
        assert n == 200
        records = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert len(records) == 1
        inner = yaml.safe_load(records[0].metadata['serialized_metadata'])
        outer = yaml.safe_load((path / 'metadata.yaml').read_text())
        assert inner == outer['rosbag2_bagfile_information']


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_other_compressions(tmp_path, compression):
    """lz4 and uncompressed chunks read back through rosbags too."""
    path = tmp_path / 'b'
    write_sample(path, n=50, compression=compression)
    with open(path / 'b_0.mcap', 'rb') as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    assert {c.compression for c in chunks} == {'' if compression == 'none' else 'lz4'}
    with AnyReader([path]) as reader:
        assert sum(1 for _ in reader.messages()) == 150


def test_our_reader_round_trip(tmp_path):
    """Our reader returns every message with topic, type, bytes, log and publish time."""
    path = tmp_path / 'b'
    write_sample(path, n=100)
    reader = bag.BagReader(path)
    messages = list(reader.messages())
    assert reader.report.ok and reader.report.messages == 300
    js = [m for m in messages if m.topic == '/joint_states']
    assert len(js) == 100
    topic, msgtype, data, log_time, publish_time = js[7]
    assert (topic, msgtype, data) == ('/joint_states', JS, joint_state(7))
    assert (log_time, publish_time) == (T0 + 7 * 10**6 + 1000, T0 + 7 * 10**6 + 500)
    only = list(reader.messages(topics=['/clock']))
    assert len(only) == 100 and {m.topic for m in only} == {'/clock'}
    assert reader.start_time() == T0
    bare = bag.BagReader(path / 'b_0.mcap')
    assert sum(1 for _ in bare.messages()) == 300
    assert bare.start_time() == T0
    assert {t.name: t.msgtype for t in bare.topics()}['/joint_states'] == JS


def test_split_by_size_and_duration(tmp_path, monkeypatch):
    """Splitting makes several complete files, listed in metadata.yaml, read as one bag."""
    path = tmp_path / 'split'
    # The writer's clock stands still: no flush_period flush. Each flush closes a chunk, so
    # under load more chunks (their headers and indexes) made a file of 20,022 bytes (load 11).
    monkeypatch.setattr('nnftsmc_ros.bags.writer.time', SimpleNamespace(monotonic=lambda: 0.0))
    info = write_sample(path, n=400, max_file_size=16000, chunk_size=2000)
    monkeypatch.undo()
    names = info['relative_file_paths']
    assert len(names) >= 3 and names[0] == 'split_0.mcap' and names[1] == 'split_1.mcap'
    assert sum(f['message_count'] for f in info['files']) == 1200
    for name in names:
        size = os.path.getsize(path / name)
        assert size < 16000 + 4000, (name, size)
        with open(path / name, 'rb') as handle:  # each file complete on its own
            summary = make_reader(handle).get_summary()
            assert len(summary.channels) == 3
    with AnyReader([path]) as reader:
        assert sum(1 for _ in reader.messages()) == 1200
    path2 = tmp_path / 'split2'
    info2 = write_sample(path2, n=400, max_file_duration=0.1)
    assert len(info2['relative_file_paths']) == 4
    assert [f['message_count'] for f in info2['files']] == [300, 300, 300, 300]
    reader = bag.BagReader(path2)
    assert sum(1 for _ in reader.messages()) == 1200 and reader.report.ok


def test_existing_and_unwritable_output(tmp_path):
    """An existing bag or an unwritable path gives a clear BagError and touches nothing."""
    path = tmp_path / 'b'
    write_sample(path, n=5)
    before = sorted(os.listdir(path))
    with pytest.raises(bag.BagError, match='already exists'):
        bag.BagWriter(path)
    assert sorted(os.listdir(path)) == before
    blocker = tmp_path / 'a_file'
    blocker.write_text('x')
    with pytest.raises(bag.BagError, match='cannot create output bag directory'):
        bag.BagWriter(blocker / 'bag')
    with pytest.raises(bag.BagError, match='not a directory'):
        bag.BagWriter(blocker)
    with pytest.raises(bag.BagError, match='cannot create'):
        bag.BagWriter('/proc/nnftsmc_bag_test')
    empty = tmp_path / 'empty'
    empty.mkdir()
    bag.BagWriter(empty).close()  # an empty directory is accepted
    assert (empty / 'empty_0.mcap').exists()


def test_bad_input_never_loses_accepted_data(tmp_path):
    """Bad writes raise BagError and leave every message accepted before and after intact."""
    path = tmp_path / 'b'
    writer = bag.BagWriter(path)
    writer.add_topic('/joint_states', JS)
    for i in range(10):
        writer.write('/joint_states', joint_state(i), T0 + i)
    bad = [
        ('/unknown', joint_state(0), T0),
        ('/joint_states', 'not bytes', T0),
        ('/joint_states', joint_state(0), -1),
        ('/joint_states', joint_state(0), 1.5),
        ('/joint_states', joint_state(0), 2**64),
    ]
    for topic, data, stamp in bad:
        with pytest.raises(bag.BagError):
            writer.write(topic, data, stamp)
    with pytest.raises(bag.BagError, match='already recorded with type'):
        writer.add_topic('/joint_states', FMA)
    with pytest.raises(bag.BagError, match='absolute'):
        writer.add_topic('relative', JS)
    for i in range(10, 20):
        writer.write('/joint_states', joint_state(i), T0 + i)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(bag.BagError, match='closed'):
        writer.write('/joint_states', joint_state(0), T0)
    with AnyReader([path]) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert stamps == [T0 + i for i in range(20)]


@pytest.mark.processes  # a writer process killed by SIGKILL
def test_killed_writer_leaves_flushed_chunks(tmp_path):
    """A process SIGKILLed after a flush period leaves every flushed message readable."""
    path = tmp_path / 'killed'
    script = textwrap.dedent(f"""
        import os, signal, sys, time
        sys.path.insert(0, {str(REPO)!r})
        from nnftsmc_ros.bags import BagWriter
        w = BagWriter({str(path)!r}, flush_period=0.2)
        w.add_topic('/x', 'std_msgs/msg/Float64MultiArray')
        payload = bytes.fromhex({command(3).hex()!r})
        for i in range(500):
            w.write('/x', payload, 10**9 + i * 10**6)
        time.sleep(0.3)
        w.write('/x', payload, 10**9 + 500 * 10**6)  # triggers the periodic flush
        for i in range(501, 520):
            w.write('/x', payload, 10**9 + i * 10**6)  # not flushed yet: may be lost
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, '-c', script], timeout=30)
    assert proc.returncode == -9
    assert not (path / 'metadata.yaml').exists()
    reader = bag.BagReader(path)
    stamps = [m.log_time for m in reader.messages()]
    assert stamps == [10**9 + i * 10**6 for i in range(501)]
    assert reader.report.truncated_files and not reader.report.ok
    assert 'truncated' in reader.report.summary()
    info = bag.reindex(path)
    assert info['message_count'] == 501
    assert bag.BagReader(path).topics()[0].message_count == 501
    repaired = bag.repair(path, tmp_path / 'repaired')
    assert 'truncated' in repaired['custom_data']['nnftsmc_ros.repair']
    with AnyReader([tmp_path / 'repaired']) as any_reader:  # rosbags needs a finished file
        stamps2 = [t for _, t, _ in any_reader.messages()]
    assert stamps2 == stamps


def test_truncated_file_reads_prefix(tmp_path):
    """A truncated .mcap yields exactly the messages of its complete chunks, and says so."""
    path = tmp_path / 'b'
    write_sample(path, n=300, chunk_size=3000)
    full = list(bag.BagReader(path).messages())
    data = (path / 'b_0.mcap').read_bytes()
    chunks = _chunk_offsets(path / 'b_0.mcap')
    assert len(chunks) >= 5
    cuts = [chunks[k][0] + chunks[k][1] // 2 for k in (1, len(chunks) // 2, len(chunks) - 1)]
    footer_start = len(data) - 8 - 29  # footer record (9 + 20 bytes) + magic
    for cut_at in cuts + [footer_start]:
        cut = tmp_path / f'cut_{cut_at}'
        cut.mkdir()
        (cut / 'b_0.mcap').write_bytes(data[:cut_at])
        reader = bag.BagReader(cut)
        got = list(reader.messages())
        if cut_at == footer_start:
            assert got == full  # every chunk was complete, only the summary is cut
        else:
            assert 0 < len(got) < len(full)
            assert got == full[:len(got)]
        assert reader.report.truncated_files == [str(cut / 'b_0.mcap')]
        assert any('truncated at byte' in e for e in reader.report.errors)
    tiny = tmp_path / 'tiny.mcap'
    tiny.write_bytes(data[:5])
    reader = bag.BagReader(tiny)
    assert list(reader.messages()) == [] and not reader.report.ok


def _chunk_offsets(mcap_path):
    with open(mcap_path, 'rb') as handle:
        return [(c.chunk_start_offset, c.chunk_length)
                for c in make_reader(handle).get_summary().chunk_indexes]


def test_corrupt_chunk_is_skipped(tmp_path):
    """Damaged chunk bytes or a damaged record length lose that chunk only, and are reported."""
    path = tmp_path / 'b'
    write_sample(path, n=300, chunk_size=3000)
    full = list(bag.BagReader(path).messages())
    mcap_path = path / 'b_0.mcap'
    chunks = _chunk_offsets(mcap_path)
    assert len(chunks) >= 5
    start, length = chunks[2]
    data = bytearray(mcap_path.read_bytes())
    for k in range(start + length // 2, start + length // 2 + 16):
        data[k] ^= 0xFF
    bad = tmp_path / 'bad_body.mcap'
    bad.write_bytes(bytes(data))
    reader = bag.BagReader(bad)
    got = list(reader.messages())
    assert reader.report.bad_chunks == 1 and not reader.report.ok
    assert 0 < len(full) - len(got) < len(full) // 2
    assert got[-1] == full[-1]  # later chunks still read
    data = bytearray(mcap_path.read_bytes())
    data[start + 1:start + 9] = (2**40).to_bytes(8, 'little')  # absurd record length
    bad2 = tmp_path / 'bad_length.mcap'
    bad2.write_bytes(bytes(data))
    reader = bag.BagReader(bad2)
    got2 = list(reader.messages())
    assert any('corrupt record' in e for e in reader.report.errors)
    assert got2[-1] == full[-1] and len(got2) < len(full)


def test_reindex_rebuilds_metadata(tmp_path):
    """Reindex of a bag without metadata.yaml gives the same counts and topics."""
    path = tmp_path / 'b'
    original = write_sample(path, n=120, max_file_size=12000, chunk_size=2000)
    os.remove(path / 'metadata.yaml')
    rebuilt = bag.reindex(path)
    assert rebuilt['message_count'] == original['message_count'] == 360
    assert rebuilt['relative_file_paths'] == original['relative_file_paths']
    assert rebuilt['starting_time'] == original['starting_time']
    assert rebuilt['duration'] == original['duration']
    assert 'nnftsmc_ros.reindex' not in rebuilt['custom_data']

    def by_name(info):
        return {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}

    assert by_name(rebuilt) == by_name(original)
    with AnyReader([path]) as reader:
        assert sum(1 for _ in reader.messages()) == 360


def test_reads_bag_written_by_rosbags(tmp_path):
    """A rosbag2 MCAP bag written by rosbags' Writer is read whole by our reader."""
    path = tmp_path / 'from_rosbags'
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn_js = writer.add_connection('/joint_states', JS, typestore=TS)
        conn_cmd = writer.add_connection('/effort_controller/commands', FMA, typestore=TS)
        for i in range(50):
            writer.write(conn_js, T0 + i * 10**7, joint_state(i))
            writer.write(conn_cmd, T0 + i * 10**7 + 1, command(i))
    reader = bag.BagReader(path)
    messages = list(reader.messages())
    assert reader.report.ok, reader.report.summary()
    assert len(messages) == 100
    assert messages[0] == ('/joint_states', JS, joint_state(0), T0, messages[0].publish_time)
    assert [m.data for m in messages if m.topic == '/effort_controller/commands'] == \
        [command(i) for i in range(50)]
    topics = {t.name: t for t in reader.topics()}
    assert topics['/joint_states'].msgtype == JS and topics['/joint_states'].message_count == 50
    assert reader.start_time() == T0
    mcaps = sorted(path.glob('*.mcap'))
    bare = bag.BagReader(mcaps[0])
    assert len(list(bare.messages())) == 100
    shutil.rmtree(path)


def test_command_line(tmp_path, capsys):
    """``python -m nnftsmc_ros.bags`` info / reindex / repair, with exit codes."""
    path = tmp_path / 'b'
    write_sample(path, n=100, chunk_size=3000)
    assert bag_tool.main(['info', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'messages: 300' in out
    assert ['/joint_states', 'sensor_msgs/msg/JointState', '100', '1000.0', 'Hz'] in [
        line.split() for line in out.splitlines()]
    cut = tmp_path / 'cut'
    cut.mkdir()
    chunks = _chunk_offsets(path / 'b_0.mcap')
    data = (path / 'b_0.mcap').read_bytes()
    (cut / 'cut_0.mcap').write_bytes(data[:chunks[2][0] + 10])
    assert bag_tool.main(['info', str(cut)]) == 2
    assert 'truncated' in capsys.readouterr().out
    assert bag_tool.main(['reindex', str(cut)]) == 2
    assert (cut / 'metadata.yaml').exists()
    assert bag_tool.main(['repair', str(cut), str(tmp_path / 'fixed')]) == 2
    with AnyReader([tmp_path / 'fixed']) as reader:
        assert 0 < sum(1 for _ in reader.messages()) < 300
    assert bag_tool.main(['info', str(tmp_path / 'nothing')]) == 1


def test_qos_of_older_bags_is_normalised():
    """Policies stored as rmw integers (metadata < 9, e.g. Humble) read as the v9 names."""
    old_style = ('- history: 1\n  depth: 10\n  reliability: 2\n  durability: 1\n'
                 '  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n'
                 '  liveliness: 1\n  liveliness_lease_duration: {sec: 0, nsec: 0}\n'
                 '  avoid_ros_namespace_conventions: false\n')
    parsed = parse_qos(old_style)
    assert parsed[0]['history'] == 'keep_last' and parsed[0]['reliability'] == 'best_effort'
    assert parsed[0]['durability'] == 'transient_local' and parsed[0]['depth'] == 10
    assert parsed[0]['liveliness'] == 'automatic'
    assert parse_qos('not: [valid') == [] and parse_qos('') == []
    v9 = parse_qos(bag.qos_to_yaml([bag.default_qos(reliability='best_effort')]))
    assert v9 == [bag.default_qos(reliability='best_effort')]


def test_summary_keeps_channels_when_first_chunk_is_damaged(tmp_path):
    """In a finished file the summary still names the channels of a damaged first chunk."""
    path = tmp_path / 'b'
    write_sample(path, n=300, chunk_size=3000)
    full = list(bag.BagReader(path).messages())
    mcap_path = path / 'b_0.mcap'
    start, length = _chunk_offsets(mcap_path)[0]
    data = bytearray(mcap_path.read_bytes())
    for k in range(start + length // 2, start + length // 2 + 16):
        data[k] ^= 0xFF
    bad = tmp_path / 'bad_first.mcap'
    bad.write_bytes(bytes(data))
    reader = bag.BagReader(bad)
    got = list(reader.messages())
    assert reader.report.bad_chunks == 1 and reader.report.skipped_messages == 0
    assert got == full[len(full) - len(got):] and 0 < len(got) < len(full)
    assert {m.msgtype for m in got} == {JS, FMA, CLOCK}
