"""The rosbag2 MCAP bag writer (no rclpy)."""

import os
import time
from typing import Dict, List, Optional

from mcap.writer import CompressionType, IndexType, Writer as McapWriter

from .errors import BagError, BagWriteError
from .metadata import bag_information, dump_yaml, TopicInfo, write_metadata
from .reader import BagReader
from .schema import normalize_type_name, qos_to_yaml, resolve_schema, type_hash
from ..files import short_text

_COMPRESSIONS = {
    'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE,
    '': CompressionType.NONE}


class _Topic:
    """Writer-side state of one topic."""

    __slots__ = ('name', 'type', 'schema', 'hash', 'qos', 'count', 'pending', 'file_count',
                 'channel_id')

    def __init__(self, name, type_name, schema, hash_string, qos):
        self.name = name
        self.type = type_name
        self.schema = schema
        self.hash = hash_string
        self.qos = qos
        self.count = 0  # messages in chunks handed to the operating system
        self.pending = 0  # messages in the chunk in progress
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

    Disk errors (a full disk, a device gone) never raise out of :meth:`write`, :meth:`flush`
    or :meth:`close` as OSError: the file in progress is abandoned (it stays readable up to
    its last complete chunk), the messages of the chunk that did not reach the disk are
    counted as lost, messages offered while the disk fails are refused with
    :class:`BagWriteError` and counted as dropped, and every ``retry_period`` s a new split
    file is tried, so recording resumes when space is freed.  :meth:`counts` then says what
    the files hold, exactly: a message counts once it is in a chunk handed to the operating
    system.
    """

    def __init__(self, path: str, compression: str = 'zstd', chunk_size: int = 1 << 20,
                 flush_period: float = 0.5, max_file_size: int = 0,
                 max_file_duration: float = 0.0, fsync: bool = True,
                 ros_distro: Optional[str] = None,
                 custom_data: Optional[Dict[str, str]] = None,
                 retry_period: float = 1.0):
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
        self._file_committed = 0
        self._schema_ids: Dict[str, int] = {}
        self._retry_period = float(retry_period)
        self._disk_error = None  # str: the file in progress failed; None: writing
        self._last_retry = 0.0
        self._lost = 0  # accepted messages whose chunk never reached the disk
        self._dropped = 0  # messages refused while the disk failed
        self._disk_errors = 0
        self._metadata_error = None  # str: metadata.yaml could not be written at close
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
        self._file_committed = 0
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
            raise BagError(f'topic name {short_text(name)} must be an absolute ROS name')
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
        if self._writer is not None:  # else registered in the next file (disk error)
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
        if self._disk_error is not None and not self._retry():
            self._dropped += 1
            raise BagWriteError(f'message on {topic} dropped: the disk failed '
                                f'({self._disk_error})')
        try:
            if self._should_split(len(data), log_time):
                self._roll_over()
            if entry.channel_id is None:
                self._register(entry)
            before = self._stream.tell()
            # Counted before the call: a disk error inside it (the chunk it closes) may
            # still leave this message on the disk, which _fail then finds.
            entry.pending += 1
            entry.file_count += 1
            self._file_count += 1
            self._writer.add_message(channel_id=entry.channel_id, log_time=log_time,
                                     data=data, publish_time=publish_time, sequence=sequence)
            if self._stream.tell() != before:
                # The mcap writer closed a chunk (chunk_size reached): push it to the disk
                # now, so that what counts as written is what the file holds.
                self._stream.flush()
                self._commit_pending()
        except OSError as err:
            self._fail(err)
            raise BagWriteError(f'disk error writing a message on {topic}: {err}') from None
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
        if self._disk_error is not None:
            self._retry()
            return
        if self._pending:
            try:
                self._writer.flush()
            except OSError as err:
                self._fail(err)
                return
            self._pending = 0
            self._commit_pending()
            if self._fsync:
                try:
                    os.fsync(self._stream.fileno())
                except OSError:
                    pass

    # -- disk errors --------------------------------------------------------------------

    def _commit_pending(self):
        for topic in self._topics.values():
            topic.count += topic.pending
            self._file_committed += topic.pending
            topic.pending = 0

    def _fail(self, err: OSError):
        """
        Abandon the file in progress after a disk error; count its unwritten messages.

        A failed write can still have put part of the chunk in progress on the disk (a
        chunk whose message index did not fit, a buffer pushed out by ``close``), so the
        file is read back once (:meth:`BagReader.scan`, tolerant of the truncated tail) and
        the pending messages found in it count as written, the others as lost.
        """
        self._disk_errors += 1
        self._disk_error = err.strerror or str(err)
        self._update_file_entry()
        try:
            self._stream.close()
        except OSError:
            pass
        held = self._held_in_file(os.path.join(self.path, self._files[-1]['path']))
        for topic in self._topics.values():
            committed = topic.file_count - topic.pending
            found = min(topic.pending, max(0, held.get(topic.name, 0) - committed))
            topic.count += found
            self._file_committed += found
            self._lost += topic.pending - found
            topic.pending = 0
        self._files[-1]['message_count'] = self._file_committed
        self._writer = None
        self._stream = None
        self._pending = 0
        self._last_retry = time.monotonic()

    @staticmethod
    def _held_in_file(path: str) -> Dict[str, int]:
        """Return the messages per topic that one (possibly truncated) file holds."""
        try:
            info = BagReader(path).scan()
        except BagError:  # the file is gone: it holds nothing
            return {}
        return {t['topic_metadata']['name']: int(t['message_count'])
                for t in info['topics_with_message_count']}

    def _retry(self) -> bool:
        """Try a new split file after a disk error (every ``retry_period`` s); True: resumed."""
        now = time.monotonic()
        if now - self._last_retry < self._retry_period:
            return False
        self._last_retry = now
        files = len(self._files)
        try:
            self._open_file()
            for topic in self._topics.values():
                self._register(topic)
            self._stream.flush()
        except (OSError, BagError) as err:
            if self._stream is not None:
                try:
                    self._stream.close()
                except OSError:
                    pass
            if len(self._files) > files:  # the new file never got its header: remove it
                try:
                    os.remove(os.path.join(self.path, self._files.pop()['path']))
                except OSError:
                    pass
            self._stream = None
            self._writer = None
            self._disk_error = getattr(err, 'strerror', None) or str(err)
            return False
        self._disk_error = None
        return True

    @property
    def pending_bytes(self) -> int:
        """Return the bytes accepted but not yet handed to the operating system (about)."""
        return self._pending

    @property
    def disk_status(self) -> Dict:
        """Return the disk-error counters: errors, lost and dropped messages, last error."""
        return {'disk_errors': self._disk_errors, 'lost': self._lost, 'dropped': self._dropped,
                'failing': self._disk_error, 'metadata_error': self._metadata_error}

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
        self._commit_pending()
        information = self.information()
        self._writer.add_metadata(
            'rosbag2', {'serialized_metadata': dump_yaml(information)})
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
        """Messages accepted and not lost so far, all topics (see :meth:`counts`)."""
        return sum(self.counts().values())

    @property
    def closed(self) -> bool:
        """Tell whether :meth:`close` ran."""
        return self._closed

    def counts(self) -> Dict[str, int]:
        """
        Return messages accepted and not lost, per topic.

        Those in chunks handed to the operating system plus those in the chunk in progress;
        after :meth:`close`, exactly what the files hold.
        """
        return {name: t.count + t.pending for name, t in self._topics.items()}

    def has_topic(self, name: str) -> bool:
        """Tell whether ``name`` was added with :meth:`add_topic`."""
        return name in self._topics

    def set_custom_data(self, key: str, value: str) -> None:
        """Set one ``custom_data`` entry of the bag information (written at close)."""
        self._custom[str(key)] = str(value)

    def topics(self) -> List[TopicInfo]:
        """Return the declared topics with their message counts."""
        return [TopicInfo(t.name, t.type, 'cdr', t.qos, t.hash, t.count)
                for t in self._topics.values()]

    def information(self) -> Dict:
        """Return the current ``rosbag2_bagfile_information`` mapping (version 9)."""
        if self._writer is not None:
            self._update_file_entry()
        return bag_information(self.topics(), [dict(f) for f in self._files],
                               self._compression_name, self._ros_distro, self._custom)

    def close(self) -> Dict:
        """Finish the MCAP file(s), write metadata.yaml; return the metadata (idempotent)."""
        if self._closed:
            return self.information()
        try:
            if self._writer is not None:
                self._finish_file()
        except OSError as err:
            self._fail(err)
        finally:
            self._closed = True
        if self._disk_errors:
            self._custom['nnftsmc_ros.disk_errors'] = (
                f'{self._disk_errors} disk error(s) ({self._disk_error or "recovered"}): '
                f'{self._lost} message(s) lost, {self._dropped} dropped')
        information = self.information()
        try:
            write_metadata(self.path, information)
        except OSError as err:
            self._disk_errors += 1
            self._metadata_error = err.strerror or str(err)
        return information

    def __enter__(self):
        """Return self for ``with BagWriter(...) as bag:``."""
        return self

    def __exit__(self, *exc):
        """Close the bag (also after an exception: keeps everything accepted)."""
        self.close()
        return False
