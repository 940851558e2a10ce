"""Bags under faults (no rclpy): a full disk, corrupt and hostile metadata, fuzzed files."""

import builtins
import copy
import errno
import io
import os
import shutil

from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros import bags as bag
from nnftsmc_ros.bags import writer as writer_module
from nnftsmc_ros.tools import bag as bag_tool
import pytest
import yaml

pytestmark = pytest.mark.unit

TOPIC = '/faults/data'
TYPE = 'std_msgs/msg/String'


class FillingFile(io.FileIO):
    """A file that takes ``budget['bytes']`` bytes in all, then fails with ENOSPC."""

    def __init__(self, path, mode, budget):
        super().__init__(path, mode)
        self.budget = budget

    def write(self, data):
        size = len(data)
        if self.budget['bytes'] < size:
            raise OSError(errno.ENOSPC, 'No space left on device')
        self.budget['bytes'] -= size
        return super().write(data)


def patch_mcap_files(monkeypatch, make):
    """Make the writer open the .mcap files it writes as ``make(path, raw mode)``."""
    real_open = builtins.open

    def fake_open(path, mode='r', *args, **kwargs):
        if str(path).endswith('.mcap') and 'b' in mode and ('x' in mode or 'w' in mode):
            return make(path, mode.replace('b', ''))
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(writer_module, 'open', fake_open, raising=False)


@pytest.fixture
def small_disk(monkeypatch):
    """Make the writer's .mcap files live on a 'disk' whose free bytes the test sets."""
    budget = {'bytes': 10**9}
    patch_mcap_files(monkeypatch,
                     lambda path, mode: io.BufferedWriter(FillingFile(path, mode, budget)))
    return budget


def payload(i):
    """Return a CDR std_msgs/String of about 200 bytes holding ``i``."""
    text = f'{i:08d}' + 'x' * 192
    body = text.encode() + b'\0'
    return b'\x00\x01\x00\x00' + len(body).to_bytes(4, 'little') + body


def read_indices(path):
    """Return the indices of the messages readable from a bag, in order."""
    return [int(m.data[8:16]) for m in bag.BagReader(path).messages()]


def test_disk_full_counts_what_the_files_hold_and_recovers(small_disk, tmp_path):
    """A disk that fills: no OSError escapes, counts == messages readable, resumes later."""
    out = tmp_path / 'full'
    writer = bag.BagWriter(out, compression='none', chunk_size=4096, retry_period=0.0)
    writer.add_topic(TOPIC, TYPE)
    small_disk['bytes'] = 30000  # header and a few chunks, then the disk is full
    attempted = refused = 0
    for i in range(600):
        attempted += 1
        try:
            writer.write(TOPIC, payload(i), 10**9 + i * 10**6)
        except bag.BagWriteError:
            refused += 1
        if i == 399:
            small_disk['bytes'] = 10**9  # space freed: the next retry opens a new file
    info = writer.close()
    status = writer.disk_status
    assert status['disk_errors'] >= 1 and status['failing'] is None
    held = read_indices(out)
    assert writer.counts()[TOPIC] == len(held) == info['message_count']
    assert status['lost'] + status['dropped'] + len(held) == attempted
    assert status['lost'] > 0 and refused >= status['dropped']
    assert held == sorted(held) and held[-1] == 599  # recording resumed in a new file
    assert len(info['relative_file_paths']) >= 2
    assert 'disk error' in info['custom_data']['nnftsmc_ros.disk_errors']
    # metadata.yaml (on the real disk) agrees with the files
    assert bag.BagReader(out).metadata['message_count'] == len(held)


def test_disk_full_at_close_still_closes(small_disk, tmp_path):
    """The disk fills while the last chunk and the footer are written: close() returns."""
    out = tmp_path / 'close'
    writer = bag.BagWriter(out, compression='none', chunk_size=1 << 20)
    writer.add_topic(TOPIC, TYPE)
    for i in range(50):
        writer.write(TOPIC, payload(i), 10**9 + i)
    small_disk['bytes'] = 0
    info = writer.close()
    assert writer.disk_status['lost'] == 50
    assert writer.counts()[TOPIC] == 0 == info['message_count']
    assert read_indices(out) == []


class ShortWriteFile(io.FileIO):
    """A file on a disk with ``budget['bytes']`` free: writes what fits, then ENOSPC."""

    def __init__(self, path, mode, budget):
        super().__init__(path, mode)
        self.budget = budget

    def write(self, data):
        if self.budget['bytes'] <= 0:
            raise OSError(errno.ENOSPC, 'No space left on device')
        data = bytes(data)[:self.budget['bytes']]
        self.budget['bytes'] -= len(data)
        return super().write(data)


class FreedAtClose(io.BufferedWriter):
    """A buffered file whose disk gets ``budget['freed']`` bytes back just before close."""

    def __init__(self, raw, budget):
        super().__init__(raw)
        self.budget = budget

    def close(self):
        self.budget['bytes'] += self.budget.pop('freed', 0)
        super().close()


@pytest.mark.parametrize('freed', [0, 8192])
@pytest.mark.parametrize('free', [9000, 13000, 17500, 21000, 26000])
def test_disk_full_mid_chunk_counts_the_messages_that_landed(monkeypatch, tmp_path, free,
                                                             freed):
    """
    A disk full mid-chunk: what the writer says it recorded is what the file holds.

    Like a real disk, the last write is cut short, and the buffer a failed flush kept can
    still land at close when space was freed meanwhile (another file removed, as on the
    tmpfs of test_recorder_process).  Lost is the rest.
    """
    budget = {'bytes': free, 'freed': freed}
    patch_mcap_files(monkeypatch, lambda path, mode: FreedAtClose(
        ShortWriteFile(path, mode, budget), budget))
    out = tmp_path / 'short'
    writer = bag.BagWriter(out, compression='none', chunk_size=4096, retry_period=1e9)
    writer.add_topic(TOPIC, TYPE)
    attempted = 300
    for i in range(attempted):
        try:
            writer.write(TOPIC, payload(i), 10**9 + i * 10**6)
        except bag.BagWriteError:
            pass
    info = writer.close()
    status = writer.disk_status
    held = read_indices(out)
    assert status['disk_errors'] >= 1 and len(held) > 0
    assert writer.counts()[TOPIC] == len(held) == info['message_count']
    assert held == list(range(len(held)))
    assert status['lost'] + status['dropped'] + len(held) == attempted


def make_bag(path, n=300):
    """Write a small complete bag of ``n`` messages; return its directory."""
    with bag.BagWriter(path, chunk_size=2048) as writer:
        writer.add_topic(TOPIC, TYPE)
        for i in range(n):
            writer.write(TOPIC, payload(i), 10**9 + i * 10**6)
    return path


def test_metadata_paths_never_leave_the_bag(tmp_path):
    """relative_file_paths pointing outside the bag are reported and never opened."""
    good = make_bag(tmp_path / 'good')
    secret = tmp_path / 'secret.mcap'
    shutil.copy(good / 'good_0.mcap', secret)
    meta_path = good / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text())
    meta['rosbag2_bagfile_information']['relative_file_paths'] = [
        '../secret.mcap', str(secret), 'good_0.mcap']
    meta_path.write_text(yaml.safe_dump(meta))
    reader = bag.BagReader(good)
    assert reader.files == [str(good / 'good_0.mcap')]
    assert sum('leaves the bag directory' in e for e in reader.report.errors) == 2
    assert len(read_indices(good)) == 300


@pytest.mark.parametrize('text', [
    'rosbag2_bagfile_information: 5', '[1, 2]', 'x: [', '\udcff\udcfe',
    'rosbag2_bagfile_information: {topics_with_message_count: [{topic_metadata: 3}]}',
    'rosbag2_bagfile_information: {relative_file_paths: 7, message_count: abc}'])
def test_corrupt_metadata_falls_back_to_the_files(tmp_path, text, capsys):
    """A corrupt metadata.yaml: reader, info and reindex say so and read the .mcap files."""
    good = make_bag(tmp_path / 'good')
    (good / 'metadata.yaml').write_text(text, errors='surrogateescape')
    reader = bag.BagReader(good)
    assert reader.report.errors
    assert len(read_indices(good)) == 300
    assert [t.name for t in reader.topics()] == [TOPIC]
    assert bag_tool.main(['info', str(good)]) == 2  # readable, but something was wrong
    assert 'messages: 300' in capsys.readouterr().out
    assert bag.reindex(good)['message_count'] == 300


def mutate(value, data):
    """Return ``value`` with one random part replaced by a hostile value (hypothesis)."""
    hostile = st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=8),
                        st.just('../../etc/passwd'), st.lists(st.integers(), max_size=3),
                        st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))
    if isinstance(value, dict) and value and data.draw(st.booleans()):
        key = data.draw(st.sampled_from(sorted(value, key=str)))
        if data.draw(st.integers(0, 3)) == 0:
            del value[key]
        else:
            value[key] = mutate(value[key], data)
        return value
    if isinstance(value, list) and value and data.draw(st.booleans()):
        index = data.draw(st.integers(0, len(value) - 1))
        value[index] = mutate(value[index], data)
        return value
    return data.draw(hostile)


@pytest.fixture(scope='module')
def pristine(tmp_path_factory):
    """Return a small complete bag and its metadata, built once."""
    path = make_bag(tmp_path_factory.mktemp('pristine') / 'b', n=120)
    return path, yaml.safe_load((path / 'metadata.yaml').read_text())


def exercise(path):
    """Use every read path of the bag tools; only BagError may come out."""
    for action in (lambda: list(bag.BagReader(path).messages()),
                   lambda: bag.BagReader(path).topics(),
                   lambda: bag.BagReader(path).start_time(),
                   lambda: bag.BagReader(path).scan(),
                   lambda: bag_tool.main(['info', str(path)]),
                   lambda: bag.reindex(path)):
        try:
            action()
        except bag.BagError:
            pass


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzzed_metadata_never_crashes(pristine, tmp_path_factory, data):
    """Random hostile metadata.yaml contents: the tools report, never raise anything else."""
    source, meta = pristine
    path = tmp_path_factory.mktemp('meta') / 'b'
    shutil.copytree(source, path)
    (path / 'metadata.yaml').write_text(yaml.safe_dump(mutate(copy.deepcopy(meta), data)))
    exercise(path)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=30),
       cut=st.one_of(st.none(), st.integers(0, 10**6)))
def test_fuzzed_mcap_bytes_never_crash(pristine, tmp_path_factory, flips, cut):
    """Random byte flips and truncations of the .mcap: read as far as it goes, no crash."""
    source, _ = pristine
    path = tmp_path_factory.mktemp('bytes') / 'b'
    shutil.copytree(source, path)
    mcap_path = path / 'b_0.mcap'
    data = bytearray(mcap_path.read_bytes())
    for position, value in flips:
        data[position % len(data)] = value
    if cut is not None:
        data = data[:cut % (len(data) + 1)]
    mcap_path.write_bytes(bytes(data))
    exercise(path)
    try:
        count = sum(1 for _ in bag.BagReader(path).messages())
    except bag.BagError:
        count = 0
    assert 0 <= count <= 120


def test_info_of_a_missing_bag_is_one_line(tmp_path, capsys):
    """Info of a bag that does not exist: exit 1 and one error line."""
    assert bag_tool.main(['info', str(tmp_path / 'nope')]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'does not exist' in err[0]


def test_writer_refuses_nothing_silently_after_disk_error(small_disk, tmp_path):
    """While the disk fails, every write raises BagWriteError and is counted as dropped."""
    out = tmp_path / 'drop'
    writer = bag.BagWriter(out, compression='none', chunk_size=1024, retry_period=3600.0)
    writer.add_topic(TOPIC, TYPE)
    small_disk['bytes'] = 5000
    outcomes = []
    for i in range(200):
        try:
            writer.write(TOPIC, payload(i), 10**9 + i)
            outcomes.append('ok')
        except bag.BagWriteError:
            outcomes.append('refused')
    writer.close()
    status = writer.disk_status
    assert outcomes.count('refused') == status['dropped'] + status['disk_errors']
    assert os.path.exists(out / 'metadata.yaml')
    assert writer.counts()[TOPIC] == len(read_indices(out))
