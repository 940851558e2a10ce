"""
Crafted bag files for the hostile-file tests (issue 24 "Files"), and a measured subprocess.

The files are built from the outside: MCAP records written with the ``mcap`` library's
record builder (any length, compression or type name, also ones the package's writer
refuses), CDR messages encoded by ``rosbags`` (not by the package under test).
"""

import os
import resource
import struct
import subprocess
import sys
import tempfile
import time

from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
from mcap.writer import CompressionType, Writer
import numpy as np
from rosbags.typesys import get_typestore, Stores
import zstandard

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAGIC = b'\x89MCAP0\r\n'
TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
T0 = 1_700_000_000 * 10**9
QOS = ('- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n'
       '  deadline: {sec: 9223372036, nsec: 854775807}\n'
       '  lifespan: {sec: 9223372036, nsec: 854775807}\n  liveliness: automatic\n'
       '  liveliness_lease_duration: {sec: 9223372036, nsec: 854775807}\n'
       '  avoid_ros_namespace_conventions: false\n')


def joint_state(sec, nanosec, position=(0.1, -0.2), velocity=(0.0, 0.0)):
    """Return CDR bytes of a JointState (joint1, joint2) stamped sec, nanosec."""
    t = TS.types
    msg = t[JS](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=''),
        name=['joint1', 'joint2'], position=np.array(position, dtype=np.float64),
        velocity=np.array(velocity, dtype=np.float64),
        effort=np.array([0.0, 0.0]))
    return bytes(TS.serialize_cdr(msg, JS))


def js_schema():
    """Return the ros2msg text of JointState (with its dependencies) from the install."""
    from nnftsmc_ros.bags import resolve_schema
    return resolve_schema(JS)


def write_mcap(path, topics, messages, compression='zstd', chunk_size=4096):
    """
    Write an MCAP file with the mcap library (no package code) and return its path.

    ``topics``: [(topic, type name, schema text)]; ``messages``: [(topic index, log time
    ns, data)].  Any type name is accepted (the package's writer refuses invalid ones).
    """
    with open(path, 'wb') as handle:
        writer = Writer(handle, chunk_size=chunk_size, compression={
            'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
            'none': CompressionType.NONE}[compression])
        writer.start(profile='ros2', library='hostile_bag_utils')
        ids = []
        for topic, type_name, text in topics:
            schema = writer.register_schema(type_name, 'ros2msg', text.encode())
            ids.append(writer.register_channel(topic, 'cdr', schema, {
                'offered_qos_profiles': QOS, 'topic_type_hash': ''}))
        for seq, (index, log_time, data) in enumerate(messages):
            writer.add_message(ids[index], log_time, data, log_time, seq)
        writer.finish()
    return str(path)


def state_bag(folder, stamps, name='run'):
    """Write a bag folder of /joint_states and /reference at the given stamps (s, ns)."""
    os.makedirs(folder, exist_ok=True)
    text = js_schema()
    msgs = []
    for i, (sec, nanosec) in enumerate(stamps):
        msgs.append((0, T0 + 2 * i * 1000, joint_state(sec, nanosec)))
        msgs.append((1, T0 + (2 * i + 1) * 1000, joint_state(sec, nanosec)))
    return write_mcap(os.path.join(folder, f'{name}_0.mcap'),
                      [('/joint_states', JS, text), ('/reference', JS, text)], msgs)


def records(*items):
    """Return the bytes of MCAP records, in order (mcap.records objects or raw bytes)."""
    builder = RecordBuilder()
    for item in items:
        if isinstance(item, (bytes, bytearray)):
            builder.write(item)
        else:
            item.write(builder)
    return builder.end()


def raw_record(opcode, length, body=b''):
    """Return a record header declaring ``length`` (any value) followed by ``body``."""
    return struct.pack('<BQ', opcode, length) + body


def bomb_file(path, declared, inflated, compression='zstd'):
    """
    Write an MCAP file: one JointState channel and one chunk of ``inflated`` zero bytes.

    The chunk declares ``declared`` bytes uncompressed (a lie when they differ); the zstd
    frame is written streaming, without a content size.  A good chunk of one message
    follows, so a reader that skips the bomb still reads one message.
    """
    text = js_schema()
    schema = Schema(id=1, name=JS, encoding='ros2msg', data=text.encode())
    channel = Channel(id=1, topic='/joint_states', message_encoding='cdr', schema_id=1,
                      metadata={'offered_qos_profiles': QOS})
    if compression == 'zstd':
        out = zstandard.ZstdCompressor(level=1, write_content_size=False).compressobj()
        block = bytes(16 << 20)
        parts = []
        left = inflated
        while left > 0:
            parts.append(out.compress(block[:min(left, len(block))]))
            left -= len(block)
        parts.append(out.flush())
        data = b''.join(parts)
    else:
        data = bytes(inflated)
    bomb = Chunk(compression=compression if compression == 'zstd' else '', data=data,
                 message_start_time=T0, message_end_time=T0, uncompressed_crc=0,
                 uncompressed_size=declared)
    inner = records(Message(channel_id=1, log_time=T0 + 1, data=joint_state(0, 0),
                            publish_time=T0 + 1, sequence=1))
    good = Chunk(compression='', data=inner, message_start_time=T0 + 1,
                 message_end_time=T0 + 1, uncompressed_crc=0, uncompressed_size=len(inner))
    body = records(Header(profile='ros2', library='bomb'), schema, channel, bomb, good,
                   Footer(summary_start=0, summary_offset_start=0, summary_crc=0))
    with open(path, 'wb') as handle:
        handle.write(MAGIC + body + MAGIC)
    return str(path)


def tool(module, *args):
    """Return the argv of ``python -m nnftsmc_ros.tools.<module> args``."""
    return [sys.executable, '-m', f'nnftsmc_ros.tools.{module}'] + [str(a) for a in args]


def run_measured(argv, timeout=60.0, limit_bytes=4 << 30, env=None, stdin=subprocess.DEVNULL):
    """
    Run a command; return a dict: rc (None if killed at ``timeout``), out, err, seconds, cpu, rss.

    ``cpu``: the child's CPU time (user + system, s); ``rss``: its own peak resident memory,
    bytes (both from ``wait4``).  ``limit_bytes`` caps
    its address space (RLIMIT_AS) so that a regression fails instead of taking the machine.
    """
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    full_env = dict(os.environ, PYTHONPATH=REPO, OMP_NUM_THREADS='1', **(env or {}))
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        start = time.monotonic()
        proc = subprocess.Popen(argv, stdout=out, stderr=err, stdin=stdin, env=full_env,
                                preexec_fn=limit, cwd=REPO)
        rc, usage = None, None
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                rc = os.waitstatus_to_exitcode(status)
                break
            if time.monotonic() - start > timeout:
                proc.kill()
                _, _, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        proc.returncode = rc if rc is not None else -9  # reaped here, not by Popen
        seconds = time.monotonic() - start
        out.seek(0)
        err.seek(0)
        return {'rc': rc, 'out': out.read().decode(errors='replace'),
                'err': err.read().decode(errors='replace'), 'seconds': seconds,
                'cpu': usage.ru_utime + usage.ru_stime, 'rss': usage.ru_maxrss * 1024}
