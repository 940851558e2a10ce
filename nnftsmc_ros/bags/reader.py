"""
A tolerant rosbag2 MCAP reader (no rclpy).

Truncated files, corrupt chunks and missing metadata are read as far as they go, with a
report of what could not be read.
"""

from array import array
import io
import mmap
import os
import re
import struct
from typing import Dict, Iterable, Iterator, List, NamedTuple, Optional
import zlib

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
import numpy as np

from .errors import BagError
from .limits import (load_yaml, MAX_CHUNK_BYTES, MAX_COMPRESSION_RATIO, MAX_METADATA_BYTES,
                     MAX_RECORD_BYTES, MIN_DECOMPRESSED_BYTES, YAMLLimitError)
from .metadata import (bag_file_paths, bag_information, check_information, METADATA_FILE,
                       MetadataError, TopicInfo)
from .schema import parse_qos
from ..files import check_regular, inside, open_regular, read_regular, short_text

MCAP_MAGIC = b'\x89MCAP0\r\n'
#: Errors kept in a report (the others are only counted).
MAX_ERRORS = 100


def _count(value) -> int:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else 0


class BagMessage(NamedTuple):
    """One message read back: topic, type, CDR bytes, log and publish time (ns)."""

    topic: str
    msgtype: str
    data: bytes
    log_time: int
    publish_time: int


class ReadReport:
    """What a read pass could and could not read (filled while iterating)."""

    def __init__(self):
        """Start empty."""
        self.files = []
        self.messages = 0
        self.chunks = 0
        self.bad_chunks = 0
        self.skipped_messages = 0
        self.corrupt_records = 0
        self.refused_files = 0
        self.truncated_files = []
        self.complete_files = []
        self.errors = []
        self.more_errors = 0

    def add_error(self, text: str):
        """Keep one error text (the first :data:`MAX_ERRORS`; the others are counted)."""
        if len(self.errors) < MAX_ERRORS:
            self.errors.append(text)
        else:
            self.more_errors += 1

    @property
    def ok(self) -> bool:
        """Tell whether every file was complete and nothing was skipped."""
        return not self.errors

    def summary(self) -> str:
        """Return a one-line human summary."""
        text = (f'read {self.messages} messages from {len(self.files)} file(s), '
                f'{self.chunks} chunk(s)')
        if self.errors:
            text += (f'; could not read: {self.bad_chunks} corrupt chunk(s), '
                     + (f'{self.corrupt_records} corrupt record(s), ' if self.corrupt_records
                        else '')
                     + (f'{self.refused_files} refused file(s), ' if self.refused_files
                        else '')
                     + f'{self.skipped_messages} message(s) without a channel, '
                     f'{len(self.truncated_files)} truncated file(s): '
                     + '; '.join(self.errors[:5]))
            more = len(self.errors) - 5 + self.more_errors
            if more > 0:
                text += f' (+{more} more)'
        return text

    def __repr__(self):
        """Return the summary."""
        return f'ReadReport({self.summary()})'


class FileScanner:
    """
    Walk the records of one MCAP file, tolerating truncation and corruption.

    Every length the file declares is checked before anything is read or allocated
    (:mod:`.limits`): a record longer than the file or than ``MAX_RECORD_BYTES`` is corrupt
    and the walk resumes at the next sound chunk; a chunk is decompressed only if its declared
    size is within ``MAX_CHUNK_BYTES`` and the file's decompression budget, and into a
    bounded buffer.  ``root``: the bag folder the file must stay in (links resolved).
    """

    def __init__(self, path: str, report: ReadReport, root: Optional[str] = None):
        self.path = path
        self.report = report
        self.root = root
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.metadata: List[Metadata] = []
        self.complete = False
        self.budget = 0

    def _error(self, text: str):
        self.report.add_error(f'{os.path.basename(self.path)}: {text}')

    def records(self, decode_chunks: bool = True, blocks: bool = False) -> Iterator:
        """
        Yield the top-level records; chunks are broken up unless decode_chunks is False.

        ``blocks``: a chunk's messages come as one :class:`ChunkMessages` (arrays of
        offsets and times, no object per message) instead of one Message each.
        """
        try:
            handle = open_regular(self.path, self.root)
        except OSError as err:
            self._error(f'cannot open: {err.strerror or err}')
            self.report.refused_files += 1
            return
        with handle:
            size = os.fstat(handle.fileno()).st_size
            if size < 8:
                self._error(f'not an MCAP file ({size} bytes)')
                self._truncated(0, size)
                return
            data = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
            try:
                if data[:8] != MCAP_MAGIC:
                    self._error('not an MCAP file (bad magic)')
                    return
                self.budget = max(MIN_DECOMPRESSED_BYTES, MAX_COMPRESSION_RATIO * size)
                self._read_summary(data, size)
                yield from self._walk(data, size, decode_chunks, blocks)
            finally:
                del data

    def _read_summary(self, data, size: int):
        """
        Take schemas and channels from the summary of a finished file, if it has one.

        So messages stay decodable when the chunk that first held their channel is damaged.
        Only Schema and Channel records of the summary section are parsed (bounded by the
        file; a damaged summary is ignored: the walk will tell).
        """
        footer = size - 8 - _FOOTER_RECORD
        if footer < 8 or data[size - 8:size] != MCAP_MAGIC or data[footer] != Opcode.FOOTER:
            return
        (length, start) = struct.unpack_from('<QQ', data, footer + 1)
        if length != _FOOTER_RECORD - 9 or not 8 <= start < footer:
            return
        pos = start
        while pos + 9 <= footer:
            opcode = data[pos]
            (length,) = struct.unpack_from('<Q', data, pos + 1)
            if length > footer - pos - 9:
                return
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                try:
                    self._remember(self._parse(opcode, data[pos + 9:pos + 9 + length], length))
                except Exception:  # noqa: B902 - a damaged summary: the walk will tell
                    return
            pos += 9 + length

    def _walk(self, data, size: int, decode_chunks: bool, blocks: bool = False) -> Iterator:
        pos = 8
        while pos < size:
            if pos + 9 > size:
                self._truncated(pos, size)
                return
            opcode = data[pos]
            (length,) = struct.unpack_from('<Q', data, pos + 1)
            body_start = pos + 9
            if length > MAX_RECORD_BYTES or length > size - body_start or not (
                    0x01 <= opcode <= 0x0F or opcode >= 0x80):
                nxt = _resync(data, pos + 1, size)
                if nxt is None and 0x01 <= opcode <= 0x0F and length > size - body_start:
                    self._truncated(pos, size)
                    return
                self.report.corrupt_records += 1
                self._error(f'corrupt record at byte {pos} (opcode {opcode:#x}, length '
                            f'{length}); '
                            + (f'resumed at byte {nxt}' if nxt is not None
                               else 'nothing readable after it'))
                if nxt is None:
                    return
                pos = nxt
                continue
            pos = body_start + length
            if opcode not in _PARSED:
                continue
            body = data[body_start:pos]
            try:
                record = self._parse(opcode, body, length)
            except Exception as err:  # noqa: B902 - any parse failure is corruption here
                self._error(f'unreadable record (opcode {opcode:#x}) at byte '
                            f'{body_start - 9}: {_brief(err)}')
                if opcode == Opcode.CHUNK:
                    self.report.bad_chunks += 1
                else:
                    self.report.corrupt_records += 1
                continue
            del body
            if isinstance(record, Chunk):
                if not decode_chunks:
                    yield record
                    continue
                try:
                    others, messages = self._open_chunk(record)
                except Exception as err:  # noqa: B902 - corrupt, undecodable, over a cap
                    self.report.bad_chunks += 1
                    self._error(f'corrupt chunk at byte {body_start - 9} '
                                f'({record.message_start_time}-{record.message_end_time} ns): '
                                f'{_brief(err)}')
                    continue
                self.report.chunks += 1
                for item in others:
                    self._remember(item)
                    yield item
                if blocks:
                    yield messages
                else:
                    yield from messages
                continue
            if opcode == Opcode.FOOTER:
                self.complete = data[pos:pos + 8] == MCAP_MAGIC
                if not self.complete:
                    self._truncated(pos, size)
                return
            self._remember(record)
            yield record
        self._truncated(pos, size)

    def _open_chunk(self, chunk: Chunk):
        """Return (schema and channel records, message iterator) of a chunk, within caps."""
        declared = chunk.uncompressed_size
        if declared > MAX_CHUNK_BYTES:
            raise ChunkError(f'declares {declared} bytes uncompressed, more than the '
                             f'{MAX_CHUNK_BYTES} read')
        if declared > self.budget:
            raise ChunkError(f'declares {declared} bytes uncompressed, past the file '
                             f'decompression budget ({MAX_COMPRESSION_RATIO}x its size, at '
                             f'least {MIN_DECOMPRESSED_BYTES} bytes): a compression bomb?')
        self.budget -= declared
        raw = decompress_chunk(chunk)
        return chunk_index(raw)

    def _truncated(self, pos: int, size: int):
        self.report.truncated_files.append(self.path)
        self._error(f'truncated at byte {pos} of {size} (no footer; the bag was not closed)')

    @staticmethod
    def _parse(opcode: int, body: bytes, length: int):
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.CHUNK:
            return Chunk.read(stream)
        if opcode == Opcode.MESSAGE:
            return Message.read(stream, length)
        if opcode == Opcode.SCHEMA:
            return Schema.read(stream)
        if opcode == Opcode.CHANNEL:
            return Channel.read(stream)
        if opcode == Opcode.METADATA:
            return Metadata.read(stream)
        if opcode == Opcode.HEADER:
            return Header.read(stream)
        if opcode == Opcode.FOOTER:
            return 'footer'
        return None

    def _remember(self, record):
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata.append(record)


class ChunkError(ValueError):
    """A chunk over a cap of :mod:`.limits`, or whose data does not decode (one line)."""


def _brief(err) -> str:
    """Return a one-line, bounded text of an exception."""
    text = str(err).replace('\n', ' ')
    if len(text) > 200:
        text = text[:200] + '...'
    return f'{type(err).__name__}: {text}' if not isinstance(err, ChunkError) else text


#: Opcodes of the top-level records the walk parses (the others are skipped by length).
_PARSED = frozenset((Opcode.CHUNK, Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL,
                     Opcode.METADATA, Opcode.HEADER, Opcode.FOOTER))
#: A Footer record: opcode, length, summary start, summary offset start, summary CRC.
_FOOTER_RECORD = 1 + 8 + 8 + 8 + 4
#: Fixed part of a Chunk body: start and end times, uncompressed size, CRC, compression
#: string length, (compression), data length.
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4 + 8
_COMPRESSIONS = (b'', b'zstd', b'lz4')
#: Fixed part of a Message body: channel id, sequence, log time, publish time.
_MESSAGE_FIXED = 2 + 4 + 8 + 8


def decompress_chunk(chunk: Chunk) -> bytes:
    """
    Return the records of a chunk, decompressed into at most its declared size.

    The declared ``uncompressed_size`` is the bound of the output (a zstd frame that says
    more, or data that inflates past it, is refused without allocating it), and the CRC is
    checked when the writer set one.
    """
    size = chunk.uncompressed_size
    if chunk.compression == '':
        raw = chunk.data
    elif chunk.compression == 'zstd':
        import zstandard
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
        parts, got = [], 0
        while got <= size:
            part = reader.read(size + 1 - got)
            if not part:
                break
            parts.append(part)
            got += len(part)
        raw = b''.join(parts)
    elif chunk.compression == 'lz4':
        import lz4.frame
        raw = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    else:
        raise ChunkError(f'unknown compression {chunk.compression[:40]!r}')
    if len(raw) > size:
        raise ChunkError(f'inflates past its declared {size} bytes')
    if len(raw) < size:
        raise ChunkError(f'decompresses to {len(raw)} bytes, declared {size}')
    if chunk.uncompressed_crc and zlib.crc32(raw) != chunk.uncompressed_crc:
        raise ChunkError('CRC mismatch')
    return raw


class ChunkMessages:
    """
    The messages of one decompressed chunk as arrays, sorted by log time (stable).

    ``raw`` the chunk's bytes; per message: ``channel`` id, ``start`` and ``end`` of its
    data in ``raw``, ``log_time``, ``publish_time``, ``sequence``.  Iterating yields
    Message records (built one at a time).
    """

    def __init__(self, raw, channel, start, end, log_time, publish_time, sequence):
        """Hold the arrays (numpy, one entry per message)."""
        self.raw = raw
        self.channel = channel
        self.start = start
        self.end = end
        self.log_time = log_time
        self.publish_time = publish_time
        self.sequence = sequence

    def __len__(self):
        """Return the number of messages."""
        return self.start.size

    def __iter__(self):
        """Yield each message as a Message record, in log-time order."""
        raw = self.raw
        for channel, sequence, log_time, publish_time, start, end in zip(
                self.channel.tolist(), self.sequence.tolist(), self.log_time.tolist(),
                self.publish_time.tolist(), self.start.tolist(), self.end.tolist()):
            yield Message(channel_id=channel, sequence=sequence, log_time=log_time,
                          publish_time=publish_time, data=raw[start:end])

    def select(self, mask):
        """Return the messages where ``mask`` is true (same raw bytes)."""
        return ChunkMessages(self.raw, self.channel[mask], self.start[mask], self.end[mask],
                             self.log_time[mask], self.publish_time[mask],
                             self.sequence[mask])


def chunk_index(raw: bytes):
    """
    Return (schema and channel records, :class:`ChunkMessages`) of decompressed chunk data.

    The whole chunk is checked before anything is returned (a record that overruns it makes
    the chunk corrupt); messages are kept as offsets (about 40 bytes per message) until
    they are read.
    """
    size = len(raw)
    others = []
    offsets = array('Q')
    pos = 0
    unpack = struct.unpack_from
    while pos < size:
        if pos + 9 > size:
            raise ChunkError(f'record header cut at byte {pos} of the chunk')
        opcode = raw[pos]
        (length,) = unpack('<Q', raw, pos + 1)
        if length > size - pos - 9:
            raise ChunkError(f'record of {length} bytes at byte {pos} overruns the chunk '
                             f'({size} bytes)')
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_FIXED:
                raise ChunkError(f'message record of {length} bytes at byte {pos}')
            offsets.append(pos)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            stream = ReadDataStream(io.BytesIO(raw[pos + 9:pos + 9 + length]))
            others.append(Schema.read(stream) if opcode == Opcode.SCHEMA
                          else Channel.read(stream))
        pos += 9 + length
    at = np.frombuffer(offsets, dtype=np.uint64).astype(np.int64)
    buf = np.frombuffer(raw, dtype=np.uint8)

    def field(offset, width, dtype):
        cols = buf[at[:, None] + np.arange(offset, offset + width)] if at.size else \
            np.zeros((0, width), dtype=np.uint8)
        return np.ascontiguousarray(cols).view(dtype).ravel().astype(np.int64) \
            if dtype != '<u8' else np.ascontiguousarray(cols).view(dtype).ravel()

    length = field(1, 8, '<u8').astype(np.int64)
    channel = field(9, 2, '<u2')
    sequence = field(11, 4, '<u4')
    log_time = field(15, 8, '<u8')
    publish_time = field(23, 8, '<u8')
    order = np.argsort(log_time, kind='stable')
    start = at + 9 + _MESSAGE_FIXED
    end = at + 9 + length
    return others, ChunkMessages(raw, channel[order], start[order], end[order],
                                 log_time[order], publish_time[order], sequence[order])


def chunk_records(raw: bytes):
    """Return (schema and channel records, iterator of Message records) of a chunk."""
    others, messages = chunk_index(raw)
    return others, iter(messages)


def _chunk_header_ok(data, pos: int, size: int) -> bool:
    """Tell whether a sound Chunk record starts at ``pos`` (its framing and header only)."""
    if pos + 9 + _CHUNK_FIXED > size or data[pos] != Opcode.CHUNK:
        return False
    (length,) = struct.unpack_from('<Q', data, pos + 1)
    if not _CHUNK_FIXED <= length <= min(size - pos - 9, MAX_RECORD_BYTES):
        return False
    body = pos + 9
    start, end, uncompressed, _, name_len = struct.unpack_from('<QQQII', data, body)
    if start > end or uncompressed > MAX_CHUNK_BYTES or name_len > 4:
        return False
    if data[body + 32:body + 32 + name_len] not in _COMPRESSIONS:
        return False
    if body + 32 + name_len + 8 > size:
        return False
    (data_len,) = struct.unpack_from('<Q', data, body + 32 + name_len)
    return data_len == length - _CHUNK_FIXED - name_len


def _resync(data, start: int, size: int) -> Optional[int]:
    """Return the offset of the next record that frames as a sound Chunk, or None."""
    pos = start
    marker = bytes([Opcode.CHUNK])
    while True:
        pos = data.find(marker, pos)
        if pos < 0:
            return None
        if _chunk_header_ok(data, pos, size):
            return pos
        pos += 1


class BagReader:
    """
    Read a rosbag2 MCAP bag (directory or bare .mcap), tolerating damage.

    Iterating :meth:`messages` yields :class:`BagMessage` in file order (messages of a chunk
    sorted by log time); a truncated or corrupt file yields what can be read and
    :attr:`report` says what could not. Works without metadata.yaml.
    """

    def __init__(self, path: str):
        """Open ``path`` (bag directory or .mcap file); raise BagError if neither."""
        self.path = os.path.abspath(os.path.expanduser(str(path)))
        self.metadata = None
        self.report = ReadReport()
        #: The folder every file must stay in (links resolved), None for a bare .mcap.
        self.root = None
        if os.path.isdir(self.path):
            self.root = self.path
            self.files = self._dir_files()
        elif os.path.lexists(self.path):
            try:
                check_regular(self.path)
            except OSError as err:
                raise BagError(f'bag {short_text(self.path)}: {err.strerror or err}') from None
            self.files = [self.path]
        else:
            raise BagError(f'bag {short_text(self.path)} does not exist')
        if not self.files:
            raise BagError(f'bag directory {short_text(self.path)} holds no readable .mcap '
                           'file' + (f' ({"; ".join(self.report.errors[:3])})'
                                     if self.report.errors else ''))
        #: What opening the bag found wrong (metadata.yaml); kept in every later report.
        self.open_errors = list(self.report.errors)
        self.open_refused = self.report.refused_files

    def _new_report(self) -> ReadReport:
        """Return a fresh report that keeps what opening the bag found (metadata.yaml)."""
        report = ReadReport()
        report.errors.extend(self.open_errors)
        report.refused_files = self.open_refused
        return report

    def _read_metadata(self, meta_path: str) -> List[str]:
        """Read metadata.yaml within the caps; return the files it lists inside the bag."""
        try:
            text = read_regular(meta_path, self.path, MAX_METADATA_BYTES).decode('utf-8')
            self.metadata, problems = check_information(load_yaml(text))
            listed, outside = bag_file_paths(self.path, self.metadata)
            problems += [f'relative_file_paths entry {short_text(p)} leaves the bag '
                         'directory; ignored' for p in outside]
        except (OSError, UnicodeError, YAMLLimitError, MetadataError) as err:
            reason = err.strerror if isinstance(err, OSError) and err.strerror else err
            problems = [f'{METADATA_FILE} unreadable ({reason}); scanning the .mcap files']
            self.metadata = None
            listed = []
        for problem in problems:
            self.report.add_error(problem)
        return listed

    def _dir_files(self) -> List[str]:
        meta_path = os.path.join(self.path, METADATA_FILE)
        listed = self._read_metadata(meta_path) if os.path.lexists(meta_path) else []
        try:
            found = [os.path.join(self.path, name) for name in os.listdir(self.path)
                     if name.endswith('.mcap') and not name.startswith('.')]
        except OSError as err:
            raise BagError(f'bag directory {short_text(self.path)}: {err.strerror or err}') \
                from None

        def order(path):
            match = re.search(r'_(\d+)\.mcap$', path)
            return (int(match.group(1)) if match else -1, path)

        found.sort(key=order)
        files, seen = [], set()
        for path in listed + found:
            if os.path.realpath(path) in seen:
                continue
            seen.add(os.path.realpath(path))
            if not os.path.lexists(path):
                self.report.add_error(f'{short_text(os.path.basename(path))} listed in '
                                      f'{METADATA_FILE} is missing')
                continue
            try:
                check_regular(inside(path, self.path))
            except OSError as err:
                self.report.refused_files += 1
                self.report.add_error(f'{short_text(os.path.basename(path))}: refused: '
                                      f'{err.strerror or err}')
                continue
            files.append(path)
        return files

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Yield the messages, optionally only those of some topics; fills the report."""
        wanted = set(topics) if topics else None
        self.report = self._new_report()
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = FileScanner(path, report, self.root)
            unknown = {}
            for record in scanner.records():
                if not isinstance(record, Message):
                    continue
                channel = scanner.channels.get(record.channel_id)
                if channel is None:
                    unknown[record.channel_id] = unknown.get(record.channel_id, 0) + 1
                    report.skipped_messages += 1
                    continue
                if wanted is not None and channel.topic not in wanted:
                    continue
                schema = scanner.schemas.get(channel.schema_id)
                report.messages += 1
                yield BagMessage(channel.topic, schema.name if schema else '',
                                 record.data, record.log_time, record.publish_time)
            for channel_id, count in unknown.items():
                report.add_error(
                    f'{os.path.basename(path)}: {count} message(s) on channel {channel_id} '
                    'whose channel record was lost')
            if scanner.complete:
                report.complete_files.append(path)

    def message_blocks(self, topics: Optional[Iterable[str]] = None) -> Iterator:
        """
        Yield the messages as blocks: (topic, type, :class:`ChunkMessages`), fills the report.

        One block per chunk and topic (a message outside chunks: a block of one), in file
        order; the same messages as :meth:`messages`, without an object per message.
        :attr:`seen_topics` is then {topic: type} of every channel the files hold.
        """
        wanted = set(topics) if topics else None
        self.report = self._new_report()
        self.seen_topics = {}
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = FileScanner(path, report, self.root)
            unknown = {}
            for record in scanner.records(blocks=True):
                if isinstance(record, Message):
                    record = ChunkMessages(
                        record.data, np.array([record.channel_id]), np.array([0]),
                        np.array([len(record.data)]), np.array([record.log_time], np.uint64),
                        np.array([record.publish_time], np.uint64),
                        np.array([record.sequence]))
                elif not isinstance(record, ChunkMessages):
                    continue
                for channel_id in np.unique(record.channel).tolist():
                    mask = record.channel == channel_id
                    channel = scanner.channels.get(channel_id)
                    if channel is None:
                        count = int(np.count_nonzero(mask))
                        unknown[channel_id] = unknown.get(channel_id, 0) + count
                        report.skipped_messages += count
                        continue
                    if wanted is not None and channel.topic not in wanted:
                        continue
                    schema = scanner.schemas.get(channel.schema_id)
                    block = record.select(mask) if not mask.all() else record
                    report.messages += len(block)
                    yield channel.topic, schema.name if schema else '', block
            for channel in scanner.channels.values():
                schema = scanner.schemas.get(channel.schema_id)
                self.seen_topics.setdefault(channel.topic, schema.name if schema else '')
            for channel_id, count in unknown.items():
                report.add_error(
                    f'{os.path.basename(path)}: {count} message(s) on channel {channel_id} '
                    'whose channel record was lost')
            if scanner.complete:
                report.complete_files.append(path)

    def __iter__(self):
        """Iterate all messages."""
        return self.messages()

    def scan(self, visit=None) -> Dict:
        """
        Read every file (decoding every chunk) and return rebuilt bag information.

        The returned mapping is ``rosbag2_bagfile_information`` version 9 built only from
        what could be read, so it holds for a truncated bag too.  ``visit(topic, log time
        ns, data)``, if given, sees every message counted (one pass for ``bag info``).
        """
        topics: Dict[str, Dict] = {}
        files = []
        self.report = self._new_report()
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = FileScanner(path, report, self.root)
            count = 0
            start = None
            end = 0
            for record in scanner.records():
                if isinstance(record, Channel):
                    entry = topics.setdefault(record.topic, {
                        'channel': record, 'count': 0, 'schema': None})
                    entry['channel'] = record
                elif isinstance(record, Message):
                    channel = scanner.channels.get(record.channel_id)
                    if channel is None:
                        report.skipped_messages += 1
                        continue
                    entry = topics.setdefault(channel.topic, {
                        'channel': channel, 'count': 0, 'schema': None})
                    entry['count'] += 1
                    schema = scanner.schemas.get(channel.schema_id)
                    if schema is not None:
                        entry['schema'] = schema.name
                    count += 1
                    report.messages += 1
                    if visit is not None:
                        visit(channel.topic, record.log_time, record.data)
                    start = record.log_time if start is None else min(start, record.log_time)
                    end = max(end, record.log_time)
            for channel in scanner.channels.values():
                schema = scanner.schemas.get(channel.schema_id)
                if schema is not None and channel.topic in topics:
                    topics[channel.topic]['schema'] = schema.name
            if scanner.complete:
                report.complete_files.append(path)
            files.append({
                'path': os.path.relpath(path, self.path) if os.path.isdir(self.path)
                else os.path.basename(path),
                'starting_time': {'nanoseconds_since_epoch': start or 0},
                'duration': {'nanoseconds': (end - start) if start is not None else 0},
                'message_count': count})
        infos = []
        for name, entry in topics.items():
            channel = entry['channel']
            infos.append(TopicInfo(
                name, entry['schema'] or '', channel.message_encoding,
                parse_qos(channel.metadata.get('offered_qos_profiles', '')),
                channel.metadata.get('topic_type_hash', ''), entry['count']))
        distro = (self.metadata or {}).get('ros_distro') or os.environ.get(
            'ROS_DISTRO') or 'jazzy'
        custom = (self.metadata or {}).get('custom_data') or {}
        return bag_information(infos, files, '', distro, custom)

    def topics(self) -> List[TopicInfo]:
        """Return the topics: from metadata.yaml when present, else from the files' records."""
        if self.metadata and self.metadata.get('topics_with_message_count') is not None:
            result = []
            for item in self.metadata['topics_with_message_count']:
                meta = item.get('topic_metadata', {})
                result.append(TopicInfo(
                    meta.get('name', ''), meta.get('type', ''),
                    meta.get('serialization_format', 'cdr'),
                    parse_qos(meta.get('offered_qos_profiles')),
                    str(meta.get('type_description_hash', '')),
                    _count(item.get('message_count'))))
            return result
        return self._topics_from_records()

    def _topics_from_records(self) -> List[TopicInfo]:
        """Return topics from the Schema and Channel records of the files."""
        seen: Dict[str, TopicInfo] = {}
        report = ReadReport()
        for path in self.files:
            scanner = FileScanner(path, report, self.root)
            for _ in scanner.records():
                pass
            for channel in scanner.channels.values():
                schema = scanner.schemas.get(channel.schema_id)
                if channel.topic not in seen:
                    seen[channel.topic] = TopicInfo(
                        channel.topic, schema.name if schema else '',
                        channel.message_encoding,
                        parse_qos(channel.metadata.get('offered_qos_profiles', '')),
                        channel.metadata.get('topic_type_hash', ''), 0)
        return list(seen.values())

    def start_time(self) -> Optional[int]:
        """Return the earliest log time (ns): from metadata.yaml, else the chunk headers."""
        if self.metadata:
            start = self.metadata.get('starting_time', {}).get('nanoseconds_since_epoch')
            if start is not None and self.metadata.get('message_count'):
                return int(start)
        best = None
        report = ReadReport()
        for path in self.files:
            for record in FileScanner(path, report, self.root).records(decode_chunks=False):
                if isinstance(record, Chunk):
                    value = record.message_start_time
                elif isinstance(record, Message):
                    value = record.log_time
                else:
                    continue
                best = value if best is None else min(best, value)
        return best
