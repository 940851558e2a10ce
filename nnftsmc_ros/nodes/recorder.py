"""
The ``recorder`` node: record topics of any type into a rosbag2 (MCAP) bag.

Parameters (all optional):

- ``topics`` (string[], default []): topics to record; empty = every topic discovered,
  also those that appear later (the graph is polled every ``discovery_period`` s).
- ``output`` (string, default ``rosbag2_<YYYY_MM_DD-HH_MM_SS>``): the bag directory; it must
  not exist (or be empty).
- ``compression`` (string, default ``zstd``): chunk compression, ``zstd``, ``lz4`` or ``none``.
- ``max_bag_size`` (int, bytes, default 0 = off), ``max_bag_duration`` (float, s, 0 = off):
  split into ``<output>_<i>.mcap`` files.
- ``exclude`` (string[], default []): topics never recorded (with ``topics`` empty).
- ``include_hidden`` (bool, default false): with ``topics`` empty, also record hidden topics.
- ``qos_depth`` (int, messages, default 1000): subscription queue depth (KEEP_LAST).
- ``discovery_period`` (float, s, default 0.5), ``report_period`` (float, s, default 0 = only
  at the end): graph polling and counter logging periods.

Messages are taken serialized (``raw=True``) and written as received: log time = reception
time (ns; the middleware's reception stamp, or the node's ROS clock with ``use_sim_time``),
publish time = the publisher's source timestamp (ns). The bag is
finalised on SIGINT, SIGTERM and node shutdown; a SIGKILL leaves an .mcap whose chunks up to
the last flush (at most 0.5 s old) are readable (see ``nnftsmc_ros.bags.reindex``).
"""

import sys
import threading
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from ..bags import BagError, BagWriter, resolve_schema, SchemaError
from ..bags import type_hash as bag_type_hash
from ..ros.diagnostics import create_diagnostics_publisher, make_array, make_status
from ..ros.messages import import_message_class, string_list
from ..ros.qos import qos_profile_dict, subscription_qos
from ..ros.runtime import run_main

FLUSH_TIMER_PERIOD = 0.1  # s; the writer flushes at most every 0.5 s when data is pending
DRAIN_BATCH = 256  # messages taken per callback from an already filled queue


def _is_hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/') if part)


class Recorder(Node):
    """Record topics into a rosbag2 MCAP bag; see the module docstring for parameters."""

    NODE_NAME = 'recorder'
    START_ERRORS = (BagError,)

    def __init__(self, **kwargs):
        """Create the node and the bag (raises BagError for a bad output)."""
        super().__init__('recorder', **kwargs)
        # dynamic typing: an empty list default would otherwise fix the type to BYTE_ARRAY
        string_array = ParameterDescriptor(dynamic_typing=True)
        self.declare_parameter('topics', [], string_array)
        self.declare_parameter('output', '')
        self.declare_parameter('compression', 'zstd')
        self.declare_parameter('max_bag_size', 0)
        self.declare_parameter('max_bag_duration', 0.0)
        self.declare_parameter('exclude', [], string_array)
        self.declare_parameter('include_hidden', False)
        self.declare_parameter('qos_depth', 1000)
        self.declare_parameter('discovery_period', 0.5)
        self.declare_parameter('report_period', 0.0)
        param = self.get_parameter
        self._wanted = [self._absolute(t) for t in string_list(param('topics').value)]
        self._exclude = {self._absolute(t) for t in string_list(param('exclude').value)}
        self._include_hidden = bool(param('include_hidden').value)
        self._depth = int(param('qos_depth').value)
        output = param('output').value or time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        self._writer = BagWriter(
            output, compression=param('compression').value, flush_period=0.5,
            max_file_size=int(param('max_bag_size').value),
            max_file_duration=float(param('max_bag_duration').value))
        self.output = self._writer.path
        self._topic_subs = {}
        self._failed = {}
        self._received = {}
        self._write_errors = 0
        self._closed = False
        # The timers' flush and discovery against close() from another thread (a caller
        # that spins the node in the background): never two of them in the writer at once.
        self._io_lock = threading.Lock()
        self._write = self._writer.write
        self._now = self.get_clock().now
        self.get_logger().info(
            f'recording {", ".join(self._wanted) if self._wanted else "all topics"} '
            f'into {self.output}')
        self.create_timer(max(0.05, float(param('discovery_period').value)), self.discover)
        self.create_timer(FLUSH_TIMER_PERIOD, self._flush)
        report = float(param('report_period').value)
        if report > 0:
            self.create_timer(report, self.report)
        self.diag_pub = create_diagnostics_publisher(self)
        self.create_timer(1.0, self.publish_diagnostics)
        self.discover()

    @staticmethod
    def _absolute(name: str) -> str:
        name = str(name).strip()
        return name if name.startswith('/') else '/' + name

    # -- discovery -------------------------------------------------------------------------

    def _selected(self, name: str) -> bool:
        if self._wanted:
            return name in self._wanted
        if name in self._exclude:
            return False
        return self._include_hidden or not _is_hidden(name)

    def discover(self) -> None:
        """Poll the graph and subscribe to every selected topic not yet recorded."""
        with self._io_lock:
            if self._closed:
                return
            for name, types in self.get_topic_names_and_types():
                if name in self._topic_subs or not self._selected(name):
                    continue
                if name in self._failed and self._failed[name][0] == tuple(types):
                    continue
                self.add_topic(name, types)

    def add_topic(self, name: str, types) -> bool:
        """
        Start recording ``name`` (of the first of ``types``); return True on success.

        A type that cannot be resolved (no Python class, no .msg) is warned about once and
        skipped; everything else keeps recording.
        """
        types = list(types)
        if not types:
            return False
        type_name = types[0]
        if len(types) > 1:
            self.get_logger().warning(
                f'topic {name} has several types {types}; recording only {type_name}')
        try:
            cls = import_message_class(type_name)
            schema = resolve_schema(type_name)
        except (ImportError, SchemaError) as err:
            self._failed[name] = (tuple(types), str(err))
            self.get_logger().warning(
                f'cannot record topic {name}: type {type_name} cannot be resolved ({err}); '
                'the other topics keep recording')
            return False
        publishers = self.get_publishers_info_by_topic(name)
        if not publishers:
            return False  # no offer yet: subscribe once a publisher (and its QoS) is known
        offered = [p.qos_profile for p in publishers]
        hashes = [str(p.topic_type_hash) for p in publishers
                  if str(p.topic_type_hash).startswith('RIHS01_')]
        hash_string = hashes[0] if hashes else bag_type_hash(type_name)
        try:
            self._writer.add_topic(name, type_name, [qos_profile_dict(q) for q in offered],
                                   hash_string, schema)
        except BagError as err:
            self._failed[name] = (tuple(types), str(err))
            self.get_logger().warning(f'cannot record topic {name}: {err}')
            return False
        self._received[name] = 0
        holder = []
        sub = self.create_subscription(
            cls, name, self._callback(name, holder), subscription_qos(offered, self._depth),
            raw=True)
        holder.append(sub)
        self._topic_subs[name] = sub
        self._failed.pop(name, None)
        self.get_logger().info(f'recording {name} ({type_name})')
        return True

    # -- recording -------------------------------------------------------------------------

    def _callback(self, topic: str, holder: list):
        """
        Return the raw-subscription callback of ``topic``.

        After the message the executor hands over, the callback also takes the messages
        already queued on the same subscription (up to DRAIN_BATCH), so a backlog costs one
        executor wake-up instead of one per message. ``holder[0]`` is the subscription.
        """
        write = self._write
        received = self._received
        now = self._now
        sim_time = bool(self.get_parameter('use_sim_time').value)

        def store(data, info):
            # ROS time when simulated, else the rmw's reception stamp (system time, ns,
            # taken when the sample arrived rather than when the executor got to it).
            log_time = (now().nanoseconds if sim_time
                        else info.get('received_timestamp') or now().nanoseconds)
            publish_time = info.get('source_timestamp') or log_time
            try:
                write(topic, data, log_time, publish_time)
            except (BagError, OSError) as err:  # bad input, or the disk (full, gone)
                self._write_errors += 1
                self.get_logger().warning(f'message on {topic} not written: {err}',
                                          throttle_duration_sec=5.0)
                return
            received[topic] += 1

        def on_message(data, info):
            store(data, info)
            sub = holder[0] if holder else None
            if sub is None or self._closed:
                return
            try:
                with sub.handle:
                    for _ in range(DRAIN_BATCH):
                        taken = sub.handle.take_message(sub.msg_type, True)
                        if taken is None:
                            break
                        store(taken[0], taken[1])
            except Exception:  # noqa: B902 - no draining (destroyed, other rclpy): fine
                holder.clear()

        return on_message

    def _flush(self):
        with self._io_lock:
            if not self._closed:
                self._writer.maybe_flush()

    def stats(self) -> dict:
        """
        Return the counters.

        ``written`` / ``total``: messages in the bag per topic (the writer's count: after a
        disk error it excludes what never reached the disk); ``received``: messages taken
        from the middleware; ``write_errors``: messages refused (bad data, the disk);
        ``disk``: the writer's disk-error counters (errors, lost, dropped, failing);
        ``failed_topics``: topics not recorded and why.
        """
        written = {name: self._writer.counts().get(name, 0) for name in self._received}
        return {'written': written, 'total': sum(written.values()),
                'received': sum(self._received.values()) + self._write_errors,
                'write_errors': self._write_errors, 'disk': self._writer.disk_status,
                'failed_topics': {k: v[1] for k, v in self._failed.items()},
                'output': self.output}

    def report(self) -> None:
        """Log the counters (a warning when the disk failed)."""
        stats = self.stats()
        per_topic = ', '.join(f'{k}: {v}' for k, v in sorted(stats['written'].items()))
        text = (f'{stats["total"]} messages recorded ({per_topic or "none"}); '
                f'{stats["write_errors"]} write errors; '
                f'not recorded: {sorted(stats["failed_topics"]) or "none"}')
        disk = stats['disk']
        if disk['disk_errors']:
            self.get_logger().warning(
                f'{text}; disk errors: {disk["disk_errors"]}, {disk["lost"]} messages lost, '
                f'{disk["dropped"]} dropped'
                + (f', still failing: {disk["failing"]}' if disk['failing'] else '')
                + (f'; metadata.yaml not written ({disk["metadata_error"]}): '
                   f'`bag reindex {self.output}` rebuilds it' if disk['metadata_error'] else ''))
        else:
            self.get_logger().info(text)

    def diagnostic_status(self):
        """
        Return (level, message, values) of the recorder's /diagnostics status.

        ERROR while the disk fails, WARN after disk or write errors or topics that cannot be
        recorded, else OK; values: the counters of :meth:`stats` and the chunk backlog.
        """
        stats = self.stats()
        disk = stats['disk']
        values = {'output': stats['output'], 'topics': len(stats['written']),
                  'messages recorded': stats['total'], 'messages received': stats['received'],
                  'write errors': stats['write_errors'], 'disk errors': disk['disk_errors'],
                  'lost': disk['lost'], 'dropped': disk['dropped'],
                  'disk failing': disk['failing'] or '',
                  'backlog bytes': self._writer.pending_bytes,
                  'topics not recorded': ', '.join(sorted(stats['failed_topics']))}
        if disk['failing']:
            return 'ERROR', f'disk failing: {disk["failing"]}', values
        if disk['disk_errors'] or stats['write_errors'] or stats['failed_topics']:
            return 'WARN', (f'{disk["lost"] + disk["dropped"]} messages lost to disk errors, '
                            f'{stats["write_errors"]} write errors, '
                            f'{len(stats["failed_topics"])} topics not recorded'), values
        return 'OK', f'recording {stats["total"]} messages', values

    def publish_diagnostics(self) -> None:
        """Publish the recorder status on /diagnostics."""
        if self._closed:
            return
        level, message, values = self.diagnostic_status()
        status = make_status('recorder', level, message, values, hardware_id=self.output)
        self.diag_pub.publish(make_array([status], self.get_clock().now().to_msg()))

    def on_exit(self) -> None:
        """Finalise the bag when the program stops."""
        self.close()

    @property
    def exit_code(self) -> int:
        """Return 1 when the disk failed (the counters say what the bag holds), else 0."""
        return 1 if self._writer.disk_status['disk_errors'] else 0

    def close(self) -> dict:
        """Stop recording and finalise the bag (summary, metadata.yaml); idempotent."""
        with self._io_lock:
            if self._closed:
                return self._writer.information()
            information = self._close_writer()
        try:
            self.report()
            self.get_logger().info(f'bag finalised: {self.output}')
        except Exception:  # noqa: B902 - logging may be gone after shutdown
            pass
        return information

    def _close_writer(self) -> dict:
        """Write what is still queued, drop the subscriptions, close the writer (locked)."""
        # Messages already delivered but not yet handed to a callback (a SIGINT right after
        # the publishers stopped) are written before the subscriptions go.
        drained = {name: self._drain(name, sub) for name, sub in self._topic_subs.items()}
        drained = {name: n for name, n in drained.items() if n}
        if drained:
            try:
                self.get_logger().info(f'written at close (still queued): {drained}')
            except Exception:  # noqa: B902 - logging may be gone after shutdown
                pass
        self._closed = True
        for sub in list(self._topic_subs.values()):
            try:
                self.destroy_subscription(sub)
            except Exception:  # noqa: B902 - best effort while shutting down
                pass
        return self._writer.close()

    def _drain(self, topic: str, sub) -> int:
        """Write every message still queued on ``sub``; return how many."""
        count = 0
        try:
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    data, info = taken
                    log_time = info.get('received_timestamp') or self._now().nanoseconds
                    try:
                        self._write(topic, data, log_time,
                                    info.get('source_timestamp') or log_time)
                    except (BagError, OSError):
                        self._write_errors += 1
                        continue
                    self._received[topic] += 1
                    count += 1
        except Exception as err:  # noqa: B902 - best effort at close (context gone, other rclpy)
            sys.stderr.write(f'recorder: could not take the rest of {topic} at close: {err!r}\n')
        return count

    def destroy_node(self):
        """Finalise the bag, then destroy the node."""
        self.close()
        return super().destroy_node()


def main(args=None):
    """
    Run the recorder until SIGINT, SIGTERM or shutdown; return the exit code.

    Signals only set a stop flag (:mod:`nnftsmc_ros.ros.stop`), so a second SIGINT while the
    bag is being finalised cannot interrupt ``close()``: the footer, the summary and
    metadata.yaml are always written (as far as the disk allows).
    """
    return run_main(Recorder, args)


if __name__ == '__main__':
    sys.exit(main())
