"""
The hostile-file fuzz, run in its own process by ``test_fuzz_bag_files.py``.

Hypothesis draws bag folders (record lengths, byte damage, truncation, compression, chunk
sizes, stamps, metadata.yaml texts and nesting, file types: FIFO, symlinks, directories,
empty files, compression bombs) and runs every file-reading path on each in-process:
``bag info``, ``bag repair``, the dataset of ``train_from_bags`` and the trainer's ``bags``
(:func:`load_bags`), and what the player calls (topics, start time, messages).  Anything
but a clean return or a BagError is a failure (printed with its traceback, exit 1).  The
parent measures this process's peak memory.  Prints one JSON line: examples and the largest
CPU time of one example (s).

Usage: ``python bag_fuzz_child.py <work dir> <examples>`` (the examples are the same every
run; ``BAG_FUZZ_RANDOM=1`` draws new ones).
"""

import contextlib
import io
import json
import os
import resource
import shutil
import struct
import sys

from hostile_bag_utils import bomb_file, MAGIC, state_bag  # the script's folder
from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros.bags import BagError, BagReader
from nnftsmc_ros.bags.dataset import load_bags
from nnftsmc_ros.tools import bag as bag_tool

WORK = sys.argv[1]
EXAMPLES = int(sys.argv[2])
LENGTHS = [0, 1, 8, 40, 2**16, 2**31, 2**32 - 1, 2**32, 2**40, 2**63, 2**64 - 1]
YAML_TEXTS = st.one_of(
    st.text(alphabet='[]{}:,&*!-? \n"\'x0123456789', max_size=3000),
    st.integers(1, 20_000).map(lambda n: 'rosbag2_bagfile_information:\n  a: ' + '[' * n),
    st.integers(1, 3000).map(lambda n: 'rosbag2_bagfile_information:\n' + ''.join(
        '  ' * i + 'k:\n' for i in range(n))),
    st.integers(1, 200_000).map(lambda n: 'rosbag2_bagfile_information:\n  version: '
                                + '9' * n),
    st.just('rosbag2_bagfile_information:\n  starting_time: {nanoseconds_since_epoch: 0}\n'
            '  message_count: 5\n'),
    st.just('rosbag2_bagfile_information:\n  relative_file_paths: [../../etc/passwd, /x]\n'),
)
stats = {'examples': 0, 'max_cpu': 0.0}


def walk(data):
    """Return the offsets of the top-level records of a valid MCAP file."""
    pos, out = len(MAGIC), []
    while pos + 9 <= len(data):
        out.append(pos)
        (length,) = struct.unpack_from('<Q', data, pos + 1)
        pos += 9 + length
    return out


@st.composite
def bag_folders(draw):
    """Draw a bag folder; return its path."""
    index = stats['examples']
    folder = os.path.join(WORK, f'b{index}')
    shutil.rmtree(folder, ignore_errors=True)
    n = draw(st.integers(0, 40))
    stamps = draw(st.lists(st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1)),
                           max_size=6))
    stamps += [(0, k * 1_000_000) for k in range(n)]
    path = state_bag(folder, stamps)
    compression = draw(st.sampled_from(['zstd', 'lz4', 'none']))
    if compression != 'zstd' or draw(st.booleans()):
        from hostile_bag_utils import js_schema, joint_state, JS, T0, write_mcap
        msgs = [(i % 2, T0 + i * 1000, joint_state(*s)) for i, s in enumerate(stamps)]
        write_mcap(path, [('/joint_states', JS, js_schema()), ('/reference', JS, js_schema())],
                   msgs, compression=compression,
                   chunk_size=draw(st.sampled_from([64, 1024, 1 << 20])))
    data = bytearray(open(path, 'rb').read())
    offsets = walk(data)
    for _ in range(draw(st.integers(0, 4))):
        kind = draw(st.sampled_from(['length', 'flip', 'truncate', 'insert', 'size']))
        if kind == 'length' and offsets:
            at = draw(st.sampled_from(offsets))
            data[at + 1:at + 9] = draw(st.sampled_from(LENGTHS)).to_bytes(8, 'little')
        elif kind == 'size' and offsets:  # a chunk's (or any record's) third u64
            at = draw(st.sampled_from(offsets)) + 9 + 16
            if at + 8 <= len(data):
                data[at:at + 8] = draw(st.sampled_from(LENGTHS)).to_bytes(8, 'little')
        elif kind == 'flip' and data:
            at = draw(st.integers(0, len(data) - 1))
            data[at] ^= draw(st.integers(1, 255))
        elif kind == 'truncate':
            del data[draw(st.integers(0, len(data))):]
        elif kind == 'insert':
            at = draw(st.integers(0, len(data)))
            data[at:at] = draw(st.binary(max_size=64))
    with open(path, 'wb') as handle:
        handle.write(bytes(data))
    extra = draw(st.sampled_from(['none', 'fifo', 'link out', 'link dev', 'dir', 'empty',
                                  'bomb', 'lying bomb']))
    other = os.path.join(folder, 'run_1.mcap')
    if extra == 'fifo':
        os.mkfifo(other)
    elif extra == 'link out':
        os.symlink(os.path.join(WORK, 'outside.mcap'), other)
    elif extra == 'link dev':
        os.symlink('/dev/zero', other)
    elif extra == 'dir':
        os.mkdir(other)
    elif extra == 'empty':
        open(other, 'wb').close()
    elif extra in ('bomb', 'lying bomb'):
        inflated = draw(st.sampled_from([1 << 20, 65 << 20, 100 << 20]))
        bomb_file(other, inflated if extra == 'bomb' else draw(st.sampled_from(
            [0, 1, 1 << 10, 1 << 20])), inflated)
    meta = draw(st.one_of(st.none(), YAML_TEXTS))
    if meta is not None:
        with open(os.path.join(folder, 'metadata.yaml'), 'w') as handle:
            handle.write(meta)
    elif draw(st.booleans()):
        os.mkfifo(os.path.join(folder, 'metadata.yaml'))
    return folder


@settings(max_examples=EXAMPLES, deadline=None, database=None,
          derandomize=not os.environ.get('BAG_FUZZ_RANDOM'),
          suppress_health_check=list(HealthCheck))
@given(bag_folders())
def fuzz(folder):
    """Every reader of a bag returns or raises BagError on any drawn folder."""
    stats['examples'] += 1
    before = resource.getrusage(resource.RUSAGE_SELF)
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        assert bag_tool.main(['info', folder]) in (0, 1, 2)
        out = folder + '_fixed'
        shutil.rmtree(out, ignore_errors=True)
        assert bag_tool.main(['repair', folder, out]) in (0, 1, 2)
    try:
        load_bags([folder])
    except BagError:
        pass
    try:
        reader = BagReader(folder)
    except BagError:
        pass
    else:
        reader.topics()
        reader.start_time()
        for _ in reader.messages():
            pass
        assert len(reader.report.summary()) < 5000
    after = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stats['max_cpu'] = max(stats['max_cpu'], cpu)
    assert cpu < 30.0, cpu
    shutil.rmtree(folder, ignore_errors=True)
    shutil.rmtree(folder + '_fixed', ignore_errors=True)


if __name__ == '__main__':
    state_bag(os.path.join(WORK, 'outside_bag'), [(0, 0)])
    shutil.copy(os.path.join(WORK, 'outside_bag', 'run_0.mcap'),
                os.path.join(WORK, 'outside.mcap'))
    fuzz()
    print(json.dumps(stats))
