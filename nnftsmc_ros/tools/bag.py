"""Command line of bags: ``bag info|reindex|repair``."""

import argparse
import datetime
import os
import struct
import sys

from ..bags import BagError, BagReader, reindex, repair
from ..bags.metadata import METADATA_FILE
from ..names import CLOCK_TOPIC


def iso_time(ns: int) -> str:
    """Return a time in ns since the epoch as ISO 8601 UTC with nanoseconds, ``...Z``."""
    seconds, rest = divmod(int(ns), 1_000_000_000)
    moment = datetime.datetime.fromtimestamp(seconds, tz=datetime.timezone.utc)
    return f'{moment:%Y-%m-%dT%H:%M:%S}.{rest:09d}Z'


def clock_seconds(data: bytes):
    """Return the sim time (s) of a CDR ``rosgraph_msgs/Clock``, None if it is malformed."""
    if len(data) < 12:
        return None
    order = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return sec + nanosec * 1e-9


class TopicTimes:
    """
    Per topic [count, first log ns, last log ns] and the /clock sim-time span, as scanned.

    Fed one message at a time by :meth:`BagReader.scan` (``visit``), so ``info`` reads the
    bag once; ``clock_span()`` is (first, last) in s or None.
    """

    def __init__(self):
        """Start empty."""
        self.times = {}
        self.clock = []

    def __call__(self, topic: str, log_time: int, data: bytes):
        """Count one message."""
        entry = self.times.get(topic)
        if entry is None:
            self.times[topic] = [1, log_time, log_time]
        else:
            entry[0] += 1
            entry[1] = min(entry[1], log_time)
            entry[2] = max(entry[2], log_time)
        if topic == CLOCK_TOPIC:
            value = clock_seconds(data)
            if value is not None:
                self.clock.append(value)

    def clock_span(self):
        """Return the (first, last) /clock sim time in s, or None without /clock."""
        return (min(self.clock), max(self.clock)) if self.clock else None


def rate_text(count: int, first: int, last: int) -> str:
    """Return a topic's mean rate over its log times, (count - 1) / (last - first), in Hz."""
    if count < 2 or last <= first:
        return 'n/a'
    return f'{(count - 1) / ((last - first) * 1e-9):.1f} Hz'


def info_text(reader: BagReader, info, seen: TopicTimes) -> str:
    """
    Return ``bag info``'s report of a scanned bag.

    Start and end as ISO 8601 UTC date-times (and ns since the epoch), the duration from
    the messages' log times (recorder clock, first to last message) in seconds, the sim
    time span of /clock if the bag has it, and per topic: type, message count and the mean
    rate over its own log times (``seen``: what the scan counted).
    """
    start = info['starting_time']['nanoseconds_since_epoch']
    duration = info['duration']['nanoseconds']
    times, clock = seen.times, seen.clock_span()
    lines = [f'bag:      {reader.path}', f'files:    {len(reader.files)}',
             f'messages: {info["message_count"]}']
    if info['message_count']:
        lines += [f'start:    {iso_time(start)} ({start} ns)',
                  f'end:      {iso_time(start + duration)} ({start + duration} ns)']
    lines.append(f'duration: {duration / 1e9:.3f} s (log time, first to last message)')
    if clock is not None:
        lines.append(f'sim time: {clock[0]:.3f} .. {clock[1]:.3f} s ({CLOCK_TOPIC}), '
                     f'{clock[1] - clock[0]:.3f} s')
    rows = [('topic', 'type', 'messages', 'rate')]
    for topic in info['topics_with_message_count']:
        meta = topic['topic_metadata']
        count, first, last = times.get(meta['name'], [0, 0, 0])
        rows.append((meta['name'], meta['type'], str(topic['message_count']),
                     rate_text(count, first, last)))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for row in rows:
        cells = [row[0].ljust(widths[0]), row[1].ljust(widths[1]), row[2].rjust(widths[2]),
                 row[3].rjust(widths[3])]
        lines.append('  ' + '  '.join(cells))
    return '\n'.join(lines)


def main(argv=None) -> int:
    """
    Command line: ``python -m nnftsmc_ros.tools.bag info|reindex|repair ...``.

    ``info <bag>``: start (ISO 8601 UTC and ns), duration (log time, s), /clock sim time,
    topics with types, message counts and rates as read from the files, and what could not
    be read (:func:`info_text`). ``reindex <bag_dir>``: rebuild metadata.yaml.
    ``repair <bag> <new_dir>``: copy the readable messages into a new complete bag.  Exit
    code 0 when the bag is undamaged, 2 when something could not be read, 1 on error.
    """
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(prog='bag',
                                     description='Inspect, reindex or repair rosbag2 MCAP '
                                     'bags (directory or .mcap).')
    parser.formatter_class = HelpFormatter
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
        seen = TopicTimes()
        info = reader.scan(visit=seen)
        report = reader.report
        print(info_text(reader, info, seen))
        print(report.summary())
        return 0 if report.ok else 2
    except BagError as err:
        print(f'bag: error: {err}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
