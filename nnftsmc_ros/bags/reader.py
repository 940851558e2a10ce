"""
A tolerant rosbag2 MCAP reader (no rclpy).

Truncated files, corrupt chunks and missing metadata are read as far as they go, with a
report of what could not be read.
"""

import glob
import io
import mmap
import os
import re
import struct
from typing import Dict, Iterable, Iterator, List, NamedTuple, Optional

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
import yaml

from .errors import BagError
from .metadata import (bag_file_paths, bag_information, check_information, METADATA_FILE,
                       MetadataError, TopicInfo)
from .schema import parse_qos

MCAP_MAGIC = b'\x89MCAP0\r\n'
_MAX_RECORD = 1 << 32  # 4 GiB, the mcap library's default record size limit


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
        self.truncated_files = []
        self.complete_files = []
        self.errors = []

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
                     f'{self.skipped_messages} message(s) without a channel, '
                     f'{len(self.truncated_files)} truncated file(s): '
                     + '; '.join(self.errors[:5]))
            if len(self.errors) > 5:
                text += f' (+{len(self.errors) - 5} more)'
        return text

    def __repr__(self):
        """Return the summary."""
        return f'ReadReport({self.summary()})'


class FileScanner:
    """Walk the records of one MCAP file, tolerating truncation and corruption."""

    def __init__(self, path: str, report: ReadReport):
        self.path = path
        self.report = report
        self.schemas: Dict[int, Schema] = {}
        self.channels: Dict[int, Channel] = {}
        self.metadata: List[Metadata] = []
        self.complete = False

    def _error(self, text: str):
        self.report.errors.append(f'{os.path.basename(self.path)}: {text}')

    def records(self, decode_chunks: bool = True) -> Iterator:
        """Yield the top-level records; chunks are broken up unless decode_chunks is False."""
        try:
            handle = open(self.path, 'rb')
        except OSError as err:
            self._error(f'cannot open: {err.strerror or err}')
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
                self._read_summary(handle)
                yield from self._walk(data, size, decode_chunks)
            finally:
                del data

    def _read_summary(self, handle):
        """
        Take schemas and channels from the summary of a finished file, if it has one.

        So messages stay decodable when the chunk that first held their channel is damaged.
        """
        try:
            summary = make_reader(handle).get_summary()
        except Exception:  # noqa: B902 - no footer or damaged summary: the walk will tell
            return
        if summary is None:
            return
        self.schemas.update(summary.schemas)
        self.channels.update(summary.channels)

    def _walk(self, data, size: int, decode_chunks: bool) -> Iterator:
        pos = 8
        while pos < size:
            if pos + 9 > size:
                self._truncated(pos, size)
                return
            opcode = data[pos]
            (length,) = struct.unpack_from('<Q', data, pos + 1)
            body_start = pos + 9
            if length > _MAX_RECORD or body_start + length > size or not (
                    0x01 <= opcode <= 0x0F or opcode >= 0x80):
                if body_start + length > size and length <= _MAX_RECORD and (
                        0x01 <= opcode <= 0x0F):
                    self._truncated(pos, size)
                    return
                nxt = self._resync(data, pos + 1)
                self._error(f'corrupt record at byte {pos}; '
                            + (f'resumed at byte {nxt}' if nxt is not None
                               else 'nothing readable after it'))
                if nxt is None:
                    return
                pos = nxt
                continue
            body = data[body_start:body_start + length]
            pos = body_start + length
            try:
                record = self._parse(opcode, body, length)
            except Exception as err:  # noqa: B902 - any parse failure is corruption here
                self._error(f'unreadable record (opcode {opcode:#x}) at byte '
                            f'{body_start - 9}: {err!r}')
                if opcode == Opcode.CHUNK:
                    self.report.bad_chunks += 1
                continue
            if record is None:
                continue
            if isinstance(record, Chunk):
                if not decode_chunks:
                    yield record
                    continue
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as err:  # noqa: B902 - corrupt or undecodable chunk
                    self.report.bad_chunks += 1
                    self._error(f'corrupt chunk at byte {body_start - 9} '
                                f'({record.message_start_time}-{record.message_end_time} ns): '
                                f'{err!r}')
                    continue
                self.report.chunks += 1
                msgs = []
                for item in inner:
                    if isinstance(item, Message):
                        msgs.append(item)
                    else:
                        self._remember(item)
                        yield item
                msgs.sort(key=lambda m: m.log_time)
                for item in msgs:
                    yield item
                continue
            if opcode == Opcode.FOOTER:
                self.complete = data[pos:pos + 8] == MCAP_MAGIC
                if not self.complete:
                    self._truncated(pos, size)
                return
            self._remember(record)
            yield record
        self._truncated(pos, size)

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

    @staticmethod
    def _resync(data: bytes, start: int) -> Optional[int]:
        """Return the offset of the next record that parses as a sound Chunk, or None."""
        pos = start
        size = len(data)
        while True:
            pos = data.find(bytes([Opcode.CHUNK]), pos)
            if pos < 0 or pos + 9 > size:
                return None
            (length,) = struct.unpack_from('<Q', data, pos + 1)
            if 40 <= length <= size - pos - 9:
                try:
                    chunk = Chunk.read(ReadDataStream(io.BytesIO(
                        data[pos + 9:pos + 9 + length])))
                    breakup_chunk(chunk, validate_crc=True)
                    return pos
                except Exception:  # noqa: B902 - not a chunk; keep scanning
                    pass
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
        if os.path.isdir(self.path):
            self.files = self._dir_files()
        elif os.path.isfile(self.path):
            self.files = [self.path]
        else:
            raise BagError(f'bag {self.path!r} does not exist')
        if not self.files:
            raise BagError(f'bag directory {self.path!r} holds no .mcap file')
        #: What opening the bag found wrong (metadata.yaml); kept in every later report.
        self.open_errors = list(self.report.errors)

    def _new_report(self) -> ReadReport:
        """Return a fresh report that keeps what opening the bag found (metadata.yaml)."""
        report = ReadReport()
        report.errors.extend(self.open_errors)
        return report

    def _dir_files(self) -> List[str]:
        meta_path = os.path.join(self.path, METADATA_FILE)
        listed = []
        if os.path.isfile(meta_path):
            try:
                with open(meta_path, encoding='utf-8') as handle:
                    raw = yaml.safe_load(handle)
                self.metadata, problems = check_information(raw)
                listed, outside = bag_file_paths(self.path, self.metadata)
                problems += [f'relative_file_paths entry {p!r} leaves the bag directory; '
                             'ignored' for p in outside]
            except (OSError, UnicodeError, yaml.YAMLError, MetadataError) as err:
                problems = [f'{METADATA_FILE} unreadable ({err}); scanning the .mcap files']
                self.metadata = None
            self.report.errors.extend(problems)
        found = glob.glob(os.path.join(self.path, '*.mcap'))

        def order(path):
            match = re.search(r'_(\d+)\.mcap$', path)
            return (int(match.group(1)) if match else -1, path)

        found.sort(key=order)
        files = [p for p in listed if os.path.isfile(p)]
        for path in listed:
            if not os.path.isfile(path):
                self.report.errors.append(f'{os.path.basename(path)} listed in '
                                          f'{METADATA_FILE} is missing')
        for path in found:
            if path not in files:
                files.append(path)
        return files

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Yield the messages, optionally only those of some topics; fills the report."""
        wanted = set(topics) if topics else None
        self.report = self._new_report()
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = FileScanner(path, report)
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
                report.errors.append(
                    f'{os.path.basename(path)}: {count} message(s) on channel {channel_id} '
                    'whose channel record was lost')
            if scanner.complete:
                report.complete_files.append(path)

    def __iter__(self):
        """Iterate all messages."""
        return self.messages()

    def scan(self) -> Dict:
        """
        Read every file (decoding every chunk) and return rebuilt bag information.

        The returned mapping is ``rosbag2_bagfile_information`` version 9 built only from
        what could be read, so it holds for a truncated bag too.
        """
        topics: Dict[str, Dict] = {}
        files = []
        self.report = self._new_report()
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = FileScanner(path, report)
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
            scanner = FileScanner(path, report)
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
            for record in FileScanner(path, report).records(decode_chunks=False):
                if isinstance(record, Chunk):
                    value = record.message_start_time
                elif isinstance(record, Message):
                    value = record.log_time
                else:
                    continue
                best = value if best is None else min(best, value)
        return best
