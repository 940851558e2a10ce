"""
Bags of a given size for the issue 24 bound (1 GB, 30 s on any file under 10 MB).

``tiny_message_file``: the crafted file of ``doc/bags.md`` (a Header, the JointState schema,
channels /joint_states and /reference, then 1 MiB chunks of tiny message pairs, zstd,
until the file has the size asked).  ``stamps``: 'same' (every message stamped 0 and logged
at one time: the chunk compresses to about 200 bytes and is repeated, so a reader gets as
many messages as its
decompression budget lets it), 'repeat' (ticks 0, 1, ... in each chunk, the same chunk
repeated: an episode per chunk) or 'distinct' (the ticks go on from chunk to chunk: as many
distinct states as the file holds).  Written with the ``mcap`` library's records and
``rosbags``' CDR encoder, not with the package under test.
"""

from hostile_bag_utils import joint_state, JS, js_schema, MAGIC, QOS, records, T0
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
import zstandard


def _chunk(first, chunk_bytes, same, level):
    """Return (chunk record bytes, ticks in it) of message pairs from tick ``first``."""
    inner, k, used = [], 0, 0
    while used < chunk_bytes - 400:
        tick = 0 if same else first + k
        data = joint_state(tick // 1000, (tick % 1000) * 1_000_000)
        for channel in (1, 2):
            log = T0 if same else T0 + 2 * (first + k) * 1000 + channel
            inner.append(Message(channel_id=channel, log_time=log, data=data,
                                 publish_time=log, sequence=0 if same else k))
            used += 9 + 22 + len(data)
        k += 1
    body = records(*inner)
    data = zstandard.ZstdCompressor(level=level).compress(body)
    return records(Chunk(compression='zstd', data=data, message_start_time=T0 + 2 * first,
                         message_end_time=T0 + 2 * (first + k) * 1000, uncompressed_crc=0,
                         uncompressed_size=len(body))), k


def tiny_message_file(path, size=10_000_000, stamps='same', chunk_bytes=1 << 20):
    """Write the crafted tiny-message file of about ``size`` bytes; return (path, chunks)."""
    text = js_schema()
    schema = Schema(id=1, name=JS, encoding='ros2msg', data=text.encode())
    channels = [Channel(id=i + 1, topic=topic, message_encoding='cdr', schema_id=1,
                        metadata={'offered_qos_profiles': QOS})
                for i, topic in enumerate(('/joint_states', '/reference'))]
    head = MAGIC + records(Header(profile='ros2', library='big_bag_utils'), schema, *channels)
    tail = records(Footer(summary_start=0, summary_offset_start=0, summary_crc=0)) + MAGIC
    chunks = 0
    with open(path, 'wb') as handle:
        handle.write(head)
        written, first = len(head) + len(tail), 0
        chunk, ticks = _chunk(0, chunk_bytes, stamps == 'same', 19)
        while written + len(chunk) <= size:
            handle.write(chunk)
            written += len(chunk)
            chunks += 1
            if stamps == 'distinct':
                first += ticks
                chunk, ticks = _chunk(first, chunk_bytes, False, 3)
        handle.write(tail)
    return str(path), chunks
