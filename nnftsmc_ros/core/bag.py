"""
rosbag2-compatible MCAP bags: schemas, a writer and a tolerant reader (no rclpy).

A bag is a directory holding ``metadata.yaml`` (``rosbag2_bagfile_information``, version 9,
``storage_identifier: mcap``) and one or more ``<dir>_<i>.mcap`` files, laid out as the
rosbag2 MCAP storage plugin of ROS 2 Jazzy writes them: profile ``ros2``, one ``ros2msg``
schema per type (the type's .msg text followed by its dependencies), one ``cdr`` channel per
topic with the metadata ``offered_qos_profiles`` and ``topic_type_hash``, chunked and
compressed data, and a ``rosbag2`` metadata record (key ``serialized_metadata``) at close.

All times are integer nanoseconds (log time = receive time, publish time = send time), all
sizes bytes, all durations given as float arguments seconds.
"""

import glob
import importlib.util
import io
import json
import mmap
import os
import re
import struct
import sys
import time
from typing import Dict, Iterable, Iterator, List, NamedTuple, Optional

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer as McapWriter
import yaml

__all__ = [
    'BagError', 'SchemaError', 'BagWriter', 'BagReader', 'BagMessage', 'TopicInfo',
    'ReadReport', 'resolve_schema', 'type_hash', 'find_interface_file', 'default_qos',
    'qos_to_yaml', 'reindex', 'repair', 'write_metadata', 'normalize_type_name',
]

MCAP_MAGIC = b'\x89MCAP0\r\n'
METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
SEPARATOR = '=' * 80
# rmw's "infinite" duration as rosbag2 Jazzy writes it (RMW_DURATION_INFINITE).
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$')
_COMPRESSIONS = {
    'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE,
    '': CompressionType.NONE}
_MAX_RECORD = 1 << 32  # 4 GiB, the mcap library's default record size limit


class BagError(Exception):
    """A bag cannot be written or read as asked (the message says why)."""


class SchemaError(BagError):
    """A message type cannot be resolved to a .msg definition."""


# --------------------------------------------------------------------------------------------
# Schemas and type hashes
# --------------------------------------------------------------------------------------------

def normalize_type_name(type_name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/msg/Type`` or ``pkg/Type``; raise SchemaError."""
    match = _TYPE_RE.match(str(type_name).strip())
    if not match:
        raise SchemaError(
            f'message type {type_name!r} is not of the form pkg/msg/Type')
    return f'{match.group(1)}/{match.group(2) or "msg"}/{match.group(3)}'


def _share_dirs(package: str) -> List[str]:
    """Return candidate ``share/<package>`` directories, most specific first."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    dirs = [os.path.join(p, 'share', package) for p in prefixes]
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        # <prefix>/lib/pythonX.Y/site-packages/<package> -> <prefix>/share/<package>
        here = os.path.abspath(list(spec.submodule_search_locations)[0])
        for _ in range(5):
            here = os.path.dirname(here)
            dirs.append(os.path.join(here, 'share', package))
    seen = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


def find_interface_file(type_name: str, extension: str = '.msg') -> str:
    """
    Return the path of the interface file (``.msg`` or ``.json``) of a type.

    Looks under ``share/<pkg>/msg/`` of every AMENT_PREFIX_PATH entry, of this Python's
    prefix and of the prefix the package's Python module is installed in.
    Raises SchemaError naming the places searched if there is none.
    """
    full = normalize_type_name(type_name)
    package, namespace, name = full.split('/')
    tried = []
    for share in _share_dirs(package):
        path = os.path.join(share, namespace, name + extension)
        if os.path.isfile(path):
            return path
        tried.append(path)
    raise SchemaError(
        f'unknown message type {full!r}: no {name}{extension} found (searched '
        f'{", ".join(tried[:4])}{" ..." if len(tried) > 4 else ""}); is the package installed '
        'and AMENT_PREFIX_PATH set?')


def _msg_dependencies(text: str, package: str) -> List[str]:
    """Return the non-primitive field types of a .msg text as ``pkg/Type``, sorted."""
    deps = set()
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2:
            continue
        field_type = parts[0]
        if '=' in parts[1] or (len(parts) > 2 and parts[2].startswith('=')):
            continue  # a constant: always of a primitive type
        field_type = field_type.split('[', 1)[0].split('<=', 1)[0]
        if field_type in PRIMITIVE_TYPES:
            continue
        if field_type == 'Header':
            field_type = 'std_msgs/Header'
        if '/' not in field_type:
            field_type = f'{package}/{field_type}'
        deps.add(field_type)
    return sorted(deps)


def resolve_schema(type_name: str) -> str:
    """
    Return the ros2msg schema text of a type with all its dependencies.

    The text is the type's .msg file, then for every dependency (depth first, each once) a
    line of 80 ``=``, a line ``MSG: pkg/Type`` (the name as the .msg files write it, which is
    what rosbag2's MCAP plugin writes) and that type's .msg text.
    Raises SchemaError with the missing type if any definition cannot be found.
    """
    root = normalize_type_name(type_name)
    seen = set()

    def load(full_name: str, depth: int) -> str:
        if depth > 50:
            raise SchemaError(f'type {root!r}: dependencies nest deeper than 50 levels')
        try:
            path = find_interface_file(full_name, '.msg')
        except SchemaError as err:
            if full_name == root:
                raise
            raise SchemaError(
                f'type {root!r} depends on {full_name!r}, which cannot be resolved: {err}'
            ) from None
        with open(path, encoding='utf-8') as handle:
            text = handle.read()
        package = full_name.split('/')[0]
        result = text
        for dep in _msg_dependencies(text, package):
            dep_full = normalize_type_name(dep)
            if dep_full in seen:
                continue
            seen.add(dep_full)
            if not result.endswith('\n'):
                result += '\n'
            result += f'{SEPARATOR}\nMSG: {dep}\n' + load(dep_full, depth + 1)
        return result

    seen.add(root)
    return load(root, 0)


def type_hash(type_name: str) -> str:
    """
    Return the type's ``RIHS01_...`` hash from its generated type description (.json).

    Returns '' when the description file is absent (rosbag2 also writes '' then).
    """
    full = normalize_type_name(type_name)
    try:
        path = find_interface_file(full, '.json')
    except SchemaError:
        return ''
    try:
        with open(path, encoding='utf-8') as handle:
            description = json.load(handle)
        for entry in description.get('type_hashes', []):
            if entry.get('type_name') == full:
                return str(entry.get('hash_string', ''))
    except (OSError, ValueError, AttributeError):
        pass
    return ''


# --------------------------------------------------------------------------------------------
# QoS profiles as rosbag2 (metadata version 9) serialises them
# --------------------------------------------------------------------------------------------

def default_qos(reliability: str = 'reliable', durability: str = 'volatile',
                depth: int = 10, history: str = 'keep_last') -> Dict:
    """Return one offered QoS profile dict in rosbag2 v9 form (policy names as strings)."""
    infinite = {'sec': INFINITE_SEC, 'nsec': INFINITE_NSEC}
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': dict(infinite), 'lifespan': dict(infinite),
        'liveliness': 'automatic', 'liveliness_lease_duration': dict(infinite),
        'avoid_ros_namespace_conventions': False,
    }


def qos_to_yaml(profiles: Optional[List[Dict]]) -> str:
    """Return the YAML text of a list of offered QoS profiles ('' for none)."""
    if not profiles:
        return ''
    return yaml.safe_dump(list(profiles), default_flow_style=False, sort_keys=False)


# rmw enum values, as bags before metadata version 9 (Humble, Iron) store the policies.
_POLICY_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


def _parse_qos(value) -> List[Dict]:
    """
    Return a list of QoS dicts from channel metadata or metadata.yaml (str or list).

    Policies stored as rmw enum integers (metadata version < 9) become the v9 names.
    """
    if not value:
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            return []
    if not isinstance(value, list):
        return []
    result = []
    for item in value:
        if not isinstance(item, dict):
            continue
        item = dict(item)
        for key, names in _POLICY_NAMES.items():
            if isinstance(item.get(key), int) and not isinstance(item.get(key), bool):
                item[key] = names.get(item[key], 'unknown')
        result.append(item)
    return result


# --------------------------------------------------------------------------------------------
# Metadata
# --------------------------------------------------------------------------------------------

class TopicInfo(NamedTuple):
    """One topic of a bag: name, type, format, offered QoS (list of dicts), hash, count."""

    name: str
    msgtype: str
    serialization_format: str
    offered_qos_profiles: List[Dict]
    type_description_hash: str
    message_count: int


def _topic_entry(info: TopicInfo) -> Dict:
    return {
        'topic_metadata': {
            'name': info.name,
            'type': info.msgtype,
            'serialization_format': info.serialization_format,
            'offered_qos_profiles': list(info.offered_qos_profiles),
            'type_description_hash': info.type_description_hash,
        },
        'message_count': int(info.message_count),
    }


def _bag_information(topics: List[TopicInfo], files: List[Dict], compression: str,
                     ros_distro: str, custom_data: Optional[Dict[str, str]]) -> Dict:
    """Return the ``rosbag2_bagfile_information`` mapping (version 9)."""
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files
              if f['message_count']]
    ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in files if f['message_count']]
    start = min(starts) if starts else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(int(f['message_count']) for f in files),
        'topics_with_message_count': [_topic_entry(t) for t in topics],
        # Chunk compression lives inside the MCAP files; rosbag2 then leaves these empty.
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': dict(custom_data or {}),
        'ros_distro': ros_distro,
    }


def write_metadata(bag_dir: str, information: Dict) -> str:
    """Write ``metadata.yaml`` atomically (temp file + rename); return its path."""
    path = os.path.join(bag_dir, METADATA_FILE)
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as handle:
        yaml.safe_dump({'rosbag2_bagfile_information': information}, handle,
                       default_flow_style=False, sort_keys=False)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------

class _Topic:
    """Writer-side state of one topic."""

    __slots__ = ('name', 'type', 'schema', 'hash', 'qos', 'count', 'file_count',
                 'channel_id')

    def __init__(self, name, type_name, schema, hash_string, qos):
        self.name = name
        self.type = type_name
        self.schema = schema
        self.hash = hash_string
        self.qos = qos
        self.count = 0
        self.file_count = 0
        self.channel_id = None


class BagWriter:
    """
    Write a rosbag2 (Jazzy, MCAP storage) bag directory.

    ``path``: the bag directory to create (must not exist, or be an empty directory).
    ``compression``: chunk compression 'zstd' (default), 'lz4' or 'none'.
    ``chunk_size``: uncompressed chunk size in bytes before a chunk is closed.
    ``flush_period``: seconds; finished data is flushed (and fsync'ed when ``fsync``) at
    least this often while messages arrive, and by :meth:`maybe_flush`; a SIGKILL loses at
    most the messages of the last period.
    ``max_file_size``: bytes, ``max_file_duration``: seconds (log time); when positive, a new
    ``<dir>_<i>.mcap`` is started once the current file reaches it (0 = no split).

    Writing a message never invalidates what was accepted before: bad input raises BagError
    before anything is written.
    """

    def __init__(self, path: str, compression: str = 'zstd', chunk_size: int = 1 << 20,
                 flush_period: float = 0.5, max_file_size: int = 0,
                 max_file_duration: float = 0.0, fsync: bool = True,
                 ros_distro: Optional[str] = None,
                 custom_data: Optional[Dict[str, str]] = None):
        """Create the bag directory and open its first file (raises BagError)."""
        if compression not in _COMPRESSIONS:
            raise BagError(f'compression {compression!r} is not one of zstd, lz4, none')
        if flush_period <= 0 or flush_period > 1.0:
            raise BagError(f'flush_period {flush_period!r} s must be in (0, 1]')
        if max_file_size < 0 or max_file_duration < 0:
            raise BagError('max_file_size and max_file_duration must be >= 0')
        self.path = os.path.abspath(os.path.expanduser(str(path)))
        self._compression_name = 'none' if compression in ('', 'none') else compression
        self._compression = _COMPRESSIONS[compression]
        self._chunk_size = int(chunk_size)
        self._flush_period = float(flush_period)
        self._max_size = int(max_file_size)
        self._max_duration_ns = int(max_file_duration * 1e9)
        self._fsync = fsync
        self._ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
        self._custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._topics: Dict[str, _Topic] = {}
        self._files: List[Dict] = []
        self._writer = None
        self._stream = None
        self._closed = False
        self._pending = 0
        self._last_flush = time.monotonic()
        self._file_start = None
        self._file_end = 0
        self._file_count = 0
        self._schema_ids: Dict[str, int] = {}
        self._check_and_create_dir()
        self._open_file()

    # -- setup --------------------------------------------------------------------------

    def _check_and_create_dir(self):
        path = self.path
        if os.path.exists(path):
            if not os.path.isdir(path):
                raise BagError(f'output {path!r} exists and is not a directory; not overwriting')
            if os.listdir(path):
                raise BagError(
                    f'output bag {path!r} already exists and is not empty; not overwriting '
                    '(choose another output or remove it)')
        else:
            try:
                os.makedirs(path)
            except OSError as err:
                raise BagError(f'cannot create output bag directory {path!r}: '
                               f'{err.strerror or err}') from None
        if not os.access(path, os.W_OK | os.X_OK):
            raise BagError(f'output bag directory {path!r} is not writable')

    def _file_name(self, index: int) -> str:
        return f'{os.path.basename(self.path.rstrip(os.sep))}_{index}.mcap'

    def _open_file(self):
        name = self._file_name(len(self._files))
        try:
            self._stream = open(os.path.join(self.path, name), 'xb')
        except OSError as err:
            raise BagError(f'cannot create {os.path.join(self.path, name)!r}: '
                           f'{err.strerror or err}') from None
        self._writer = McapWriter(
            self._stream, chunk_size=self._chunk_size, compression=self._compression,
            index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
            use_chunking=True, use_statistics=True, use_summary_offsets=True)
        self._writer.start(profile='ros2', library='nnftsmc_ros/bag (mcap-python)')
        self._files.append({
            'path': name, 'starting_time': {'nanoseconds_since_epoch': 0},
            'duration': {'nanoseconds': 0}, 'message_count': 0})
        self._schema_ids = {}
        self._file_start = None
        self._file_end = 0
        self._file_count = 0
        self._pending = 0
        for topic in self._topics.values():
            topic.channel_id = None
            topic.file_count = 0
        # Header written: make it visible at once.
        self._stream.flush()

    def _register(self, topic: _Topic):
        schema_id = self._schema_ids.get(topic.type)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=topic.type, encoding='ros2msg', data=topic.schema.encode('utf-8'))
            self._schema_ids[topic.type] = schema_id
        topic.channel_id = self._writer.register_channel(
            topic=topic.name, message_encoding='cdr', schema_id=schema_id,
            metadata={'offered_qos_profiles': qos_to_yaml(topic.qos),
                      'topic_type_hash': topic.hash})

    def add_topic(self, name: str, type_name: str, offered_qos_profiles=None,
                  type_description_hash: Optional[str] = None,
                  schema: Optional[str] = None) -> None:
        """
        Declare a topic (idempotent for the same type).

        ``type_name``: 'pkg/msg/Type'; its schema comes from :func:`resolve_schema` unless
        ``schema`` (ros2msg text) is given, its hash from :func:`type_hash` unless given.
        ``offered_qos_profiles``: list of QoS dicts (see :func:`default_qos`).
        Raises SchemaError for an unknown type, BagError for a topic already declared with
        another type or a closed bag; the bag is unchanged then.
        """
        self._check_open()
        if not isinstance(name, str) or not name.startswith('/') or len(name) < 2:
            raise BagError(f'topic name {name!r} must be an absolute ROS name')
        full = normalize_type_name(type_name)
        existing = self._topics.get(name)
        if existing is not None:
            if existing.type != full:
                raise BagError(f'topic {name!r} already recorded with type {existing.type}, '
                               f'not {full}')
            return
        text = schema if schema is not None else resolve_schema(full)
        hash_string = (type_description_hash if type_description_hash is not None
                       else type_hash(full))
        qos = [dict(q) for q in (offered_qos_profiles or [])]
        topic = _Topic(name, full, text, hash_string, qos)
        self._register(topic)
        self._topics[name] = topic

    # -- writing ------------------------------------------------------------------------

    def _check_open(self):
        if self._closed:
            raise BagError(f'bag {self.path!r} is closed')

    def write(self, topic: str, data, log_time: int, publish_time: Optional[int] = None,
              sequence: int = 0) -> None:
        """
        Append one serialized (CDR) message.

        ``log_time`` (receive) and ``publish_time`` (send, default = log time) are integer
        nanoseconds since the epoch of the clock used. Raises BagError on an undeclared
        topic, non-bytes data or a time outside [0, 2**64); nothing is written then.
        """
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'topic {topic!r} was not declared with add_topic()')
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise BagError(f'message data for {topic!r} must be bytes, not '
                           f'{type(data).__name__}')
        if publish_time is None:
            publish_time = log_time
        for value, what in ((log_time, 'log_time'), (publish_time, 'publish_time')):
            if isinstance(value, bool) or not isinstance(value, int) or not (
                    0 <= value < (1 << 64)):
                raise BagError(f'{what} {value!r} must be an integer ns in [0, 2**64)')
        if not isinstance(sequence, int) or not 0 <= sequence < (1 << 32):
            sequence = 0
        data = bytes(data)
        if self._should_split(len(data), log_time):
            self._roll_over()
        if entry.channel_id is None:
            self._register(entry)
        self._writer.add_message(channel_id=entry.channel_id, log_time=log_time, data=data,
                                 publish_time=publish_time, sequence=sequence)
        entry.count += 1
        entry.file_count += 1
        self._file_count += 1
        self._pending += len(data) + 31
        if self._file_start is None or log_time < self._file_start:
            self._file_start = log_time
        if log_time > self._file_end:
            self._file_end = log_time
        self.maybe_flush()

    def _should_split(self, size: int, log_time: int) -> bool:
        if self._file_count == 0:
            return False
        if self._max_size > 0 and self._stream.tell() + self._pending + size > self._max_size:
            return True
        if self._max_duration_ns > 0 and self._file_start is not None and (
                log_time - self._file_start >= self._max_duration_ns):
            return True
        return False

    def maybe_flush(self, now: Optional[float] = None) -> bool:
        """Flush if ``flush_period`` seconds (monotonic) passed since the last flush."""
        if self._closed:
            return False
        now = time.monotonic() if now is None else now
        if now - self._last_flush >= self._flush_period:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the chunk in progress and push it to disk (fsync when enabled)."""
        self._check_open()
        self._last_flush = time.monotonic()
        if self._pending:
            self._writer.flush()
            self._pending = 0
            if self._fsync:
                try:
                    os.fsync(self._stream.fileno())
                except OSError:
                    pass

    def _update_file_entry(self):
        entry = self._files[-1]
        start = self._file_start or 0
        entry['starting_time']['nanoseconds_since_epoch'] = start
        entry['duration']['nanoseconds'] = max(0, self._file_end - start) if (
            self._file_count) else 0
        entry['message_count'] = self._file_count

    def _finish_file(self):
        self._update_file_entry()
        self._writer.flush()
        information = self.information()
        self._writer.add_metadata(
            'rosbag2', {'serialized_metadata': yaml.safe_dump(
                information, default_flow_style=False, sort_keys=False)})
        self._writer.finish()
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()
        self._writer = None
        self._stream = None

    def _roll_over(self):
        self._finish_file()
        self._open_file()
        for topic in self._topics.values():
            self._register(topic)

    # -- state --------------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        """Messages accepted so far, all topics."""
        return sum(t.count for t in self._topics.values())

    @property
    def closed(self) -> bool:
        """Tell whether :meth:`close` ran."""
        return self._closed

    def counts(self) -> Dict[str, int]:
        """Return messages accepted per topic."""
        return {name: t.count for name, t in self._topics.items()}

    def topics(self) -> List[TopicInfo]:
        """Return the declared topics with their message counts."""
        return [TopicInfo(t.name, t.type, 'cdr', t.qos, t.hash, t.count)
                for t in self._topics.values()]

    def information(self) -> Dict:
        """Return the current ``rosbag2_bagfile_information`` mapping (version 9)."""
        if self._writer is not None:
            self._update_file_entry()
        return _bag_information(self.topics(), [dict(f) for f in self._files],
                                self._compression_name, self._ros_distro, self._custom)

    def close(self) -> Dict:
        """Finish the MCAP file(s), write metadata.yaml; return the metadata (idempotent)."""
        if self._closed:
            return self.information()
        try:
            if self._writer is not None:
                self._finish_file()
        finally:
            self._closed = True
        information = self.information()
        write_metadata(self.path, information)
        return information

    def __enter__(self):
        """Return self for ``with BagWriter(...) as bag:``."""
        return self

    def __exit__(self, *exc):
        """Close the bag (also after an exception: keeps everything accepted)."""
        self.close()
        return False


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------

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


class _FileScanner:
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

    def _dir_files(self) -> List[str]:
        meta_path = os.path.join(self.path, METADATA_FILE)
        listed = []
        if os.path.isfile(meta_path):
            try:
                with open(meta_path, encoding='utf-8') as handle:
                    self.metadata = yaml.safe_load(handle)['rosbag2_bagfile_information']
                listed = [os.path.join(self.path, p)
                          for p in self.metadata.get('relative_file_paths', [])]
            except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
                self.report.errors.append(f'{METADATA_FILE} unreadable ({err!r}); scanning')
                self.metadata = None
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
        self.report = ReadReport()
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = _FileScanner(path, report)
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
        self.report = ReadReport()
        report = self.report
        for path in self.files:
            report.files.append(path)
            scanner = _FileScanner(path, report)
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
                    entry = topics[channel.topic]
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
                if schema is not None:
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
                _parse_qos(channel.metadata.get('offered_qos_profiles', '')),
                channel.metadata.get('topic_type_hash', ''), entry['count']))
        distro = (self.metadata or {}).get('ros_distro') or os.environ.get(
            'ROS_DISTRO') or 'jazzy'
        custom = (self.metadata or {}).get('custom_data') or {}
        return _bag_information(infos, files, '', distro, custom)

    def topics(self) -> List[TopicInfo]:
        """Return the topics: from metadata.yaml when present, else from the files' records."""
        if self.metadata and self.metadata.get('topics_with_message_count') is not None:
            result = []
            for item in self.metadata['topics_with_message_count']:
                meta = item.get('topic_metadata', {})
                result.append(TopicInfo(
                    meta.get('name', ''), meta.get('type', ''),
                    meta.get('serialization_format', 'cdr'),
                    _parse_qos(meta.get('offered_qos_profiles')),
                    meta.get('type_description_hash', ''), int(item.get('message_count', 0))))
            return result
        return self._topics_from_records()

    def _topics_from_records(self) -> List[TopicInfo]:
        """Return topics from the Schema and Channel records of the files."""
        seen: Dict[str, TopicInfo] = {}
        report = ReadReport()
        for path in self.files:
            scanner = _FileScanner(path, report)
            for _ in scanner.records():
                pass
            for channel in scanner.channels.values():
                schema = scanner.schemas.get(channel.schema_id)
                if channel.topic not in seen:
                    seen[channel.topic] = TopicInfo(
                        channel.topic, schema.name if schema else '',
                        channel.message_encoding,
                        _parse_qos(channel.metadata.get('offered_qos_profiles', '')),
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
            for record in _FileScanner(path, report).records(decode_chunks=False):
                if isinstance(record, Chunk):
                    value = record.message_start_time
                elif isinstance(record, Message):
                    value = record.log_time
                else:
                    continue
                best = value if best is None else min(best, value)
        return best


def reindex(path: str) -> Dict:
    """
    Rebuild ``metadata.yaml`` of a bag directory from its .mcap files (like reindex).

    Returns the rebuilt ``rosbag2_bagfile_information``; the reader's report of what could
    not be read is in ``information['custom_data']`` only if something was lost (key
    ``nnftsmc_ros.reindex``).
    """
    reader = BagReader(path)
    if not os.path.isdir(reader.path):
        raise BagError(f'reindex needs a bag directory, not {reader.path!r}')
    reader.metadata = None
    information = reader.scan()
    if reader.report.errors:
        information['custom_data'] = dict(information.get('custom_data') or {})
        information['custom_data']['nnftsmc_ros.reindex'] = reader.report.summary()
    write_metadata(reader.path, information)
    return information


def repair(source: str, output: str, compression: str = 'zstd') -> Dict:
    """
    Copy every readable message of a damaged bag into a new, complete bag.

    ``source``: bag directory or .mcap (e.g. left by a SIGKILL: no footer, no
    metadata.yaml); ``output``: the new bag directory (must not exist). Readers that need a
    finished MCAP (rosbags, the mcap indexed reader) then open it. Schemas, QoS and type
    hashes are kept; log and publish times are kept. Returns the new bag information, with
    what could not be read in ``custom_data['nnftsmc_ros.repair']`` when anything was lost.
    """
    reader = BagReader(source)
    report = ReadReport()
    writer = BagWriter(output, compression=compression)
    try:
        for path in reader.files:
            report.files.append(path)
            scanner = _FileScanner(path, report)
            for record in scanner.records():
                if not isinstance(record, Message):
                    continue
                channel = scanner.channels.get(record.channel_id)
                if channel is None:
                    report.skipped_messages += 1
                    continue
                if channel.topic not in writer._topics:
                    schema = scanner.schemas.get(channel.schema_id)
                    if schema is None:
                        report.skipped_messages += 1
                        continue
                    writer.add_topic(
                        channel.topic, schema.name,
                        _parse_qos(channel.metadata.get('offered_qos_profiles', '')),
                        channel.metadata.get('topic_type_hash', ''),
                        schema=schema.data.decode('utf-8', errors='replace'))
                writer.write(channel.topic, record.data, record.log_time, record.publish_time,
                             record.sequence)
                report.messages += 1
        if report.errors:
            writer._custom['nnftsmc_ros.repair'] = report.summary()
    finally:
        information = writer.close()
    return information


def main(argv=None) -> int:
    """
    Command line: ``python -m nnftsmc_ros.core.bag info|reindex|repair ...``.

    ``info <bag>``: topics, types and message counts as read from the files, and what could
    not be read. ``reindex <bag_dir>``: rebuild metadata.yaml. ``repair <bag> <new_dir>``:
    copy the readable messages into a new complete bag. Exit code 0 when the bag is
    undamaged, 2 when something could not be read, 1 on error.
    """
    import argparse
    parser = argparse.ArgumentParser(prog='python -m nnftsmc_ros.core.bag',
                                     description='Inspect, reindex or repair rosbag2 MCAP '
                                     'bags (directory or .mcap).')
    sub = parser.add_subparsers(dest='command', required=True)
    sub.add_parser('info', help='list topics and counts').add_argument('bag')
    sub.add_parser('reindex', help='rebuild metadata.yaml').add_argument('bag')
    rep = sub.add_parser('repair', help='copy readable messages into a new bag')
    rep.add_argument('bag')
    rep.add_argument('output')
    args = parser.parse_args(argv)
    try:
        if args.command == 'reindex':
            info = reindex(args.bag)
            print(f'wrote {os.path.join(args.bag, METADATA_FILE)}: '
                  f'{info["message_count"]} messages')
            return 2 if 'nnftsmc_ros.reindex' in info['custom_data'] else 0
        if args.command == 'repair':
            info = repair(args.bag, args.output)
            print(f'wrote {args.output}: {info["message_count"]} messages')
            lost = info['custom_data'].get('nnftsmc_ros.repair')
            if lost:
                print(lost)
            return 2 if lost else 0
        reader = BagReader(args.bag)
        reader.metadata = None
        info = reader.scan()
        seconds = info['duration']['nanoseconds'] / 1e9
        print(f'bag: {reader.path}\nfiles: {len(reader.files)}\n'
              f'messages: {info["message_count"]}\nduration: {seconds:.3f} s\n'
              f'start: {info["starting_time"]["nanoseconds_since_epoch"]} ns')
        for topic in info['topics_with_message_count']:
            meta = topic['topic_metadata']
            print(f'  {meta["name"]}  {meta["type"]}  {topic["message_count"]}')
        print(reader.report.summary())
        return 0 if reader.report.ok else 2
    except BagError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
