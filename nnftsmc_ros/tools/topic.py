"""
``nnftsmc topic list|info|hz|type|echo``: the graph's topics, like ``ros2 topic``.

Usage::

    nnftsmc topic list [-t]                 # every topic (-t: with its type), sorted
    nnftsmc topic info /joint_states [-v]   # type, publisher and subscription counts
    nnftsmc topic hz /joint_states [--window 1000]   # receive rate every second
    nnftsmc topic type /joint_states
    nnftsmc topic echo /joint_states ...    # = nnftsmc echo

As ``ros2 topic`` without its daemon: ``list`` and ``info`` look at the graph for
``--spin-time`` s (default 1) first (a new participant discovers the others' endpoints in
that time; a count can be short on a loaded machine), ``info``, ``type`` and ``hz`` wait up
to ``--timeout`` s for the topic.  ``hz``
prints, once a second, the rate over the last ``--window`` messages (default 10,000) and
the min, max and standard deviation of the gaps between them, from the receive times
(``time.monotonic``), in ``ros2 topic hz``'s layout; it takes the raw bytes (no
deserialisation), so it keeps up with 1 kHz.  ``--duration S`` ends it after S s (with a
last line); otherwise Ctrl-C ends it (exit 130).
"""

import argparse
import collections
import sys
import time
from typing import List, Optional

from nnftsmc_ros.tools.topics import (
    message_class, run_session_verb, split_ros_args, subscriber_qos, ToolError,
    wait_for_types)


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``topic``."""
    from nnftsmc_ros.tools.cli import HelpFormatter, sub_verb_parser
    parser, verbs = sub_verb_parser(
        'topic', 'The topics of the graph, like ros2 topic (list, info, hz, type, echo).',
        ['list', 'info', 'hz', 'type', 'echo'])
    listing = verbs.add_parser('list', help='list the topics', formatter_class=HelpFormatter)
    listing.add_argument('-t', '--show-types', action='store_true',
                         help='show the type of each topic')
    listing.add_argument('-c', '--count-topics', action='store_true',
                         help='print only the number of topics')
    listing.add_argument('--include-hidden-topics', action='store_true',
                         help='also list hidden topics (a name part starting with _)')
    listing.add_argument('--spin-time', type=float, default=1.0, metavar='S',
                         help='seconds to look at the graph before listing')
    info = verbs.add_parser('info', help='type and publisher / subscription counts',
                            formatter_class=HelpFormatter)
    info.add_argument('topic')
    info.add_argument('-v', '--verbose', action='store_true',
                      help='each endpoint: node, QoS')
    info.add_argument('--timeout', type=float, default=5.0, metavar='S',
                      help='seconds to wait for the topic to appear')
    info.add_argument('--spin-time', type=float, default=1.0, metavar='S',
                      help='seconds to look at the graph before counting (discovery of the '
                      'other endpoints)')
    kind = verbs.add_parser('type', help="the topic's type", formatter_class=HelpFormatter)
    kind.add_argument('topic')
    kind.add_argument('--timeout', type=float, default=5.0, metavar='S',
                      help='seconds to wait for the topic to appear')
    hz = verbs.add_parser('hz', help='the rate a topic is received at',
                          formatter_class=HelpFormatter)
    hz.add_argument('topic')
    hz.add_argument('-w', '--window', type=_positive_int, default=10000, metavar='N',
                    help='the rate over the last N messages')
    hz.add_argument('--duration', type=float, default=0.0, metavar='S',
                    help='stop after S seconds (0: until Ctrl-C)')
    hz.add_argument('--timeout', type=float, default=10.0, metavar='S',
                    help='seconds to wait for the topic to appear')
    echo = verbs.add_parser('echo', help='print the messages (nnftsmc echo --help)',
                            add_help=False)
    echo.add_argument('rest', nargs=argparse.REMAINDER)
    return parser


def _positive_int(text):
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {value}')
    return value


def _hidden(name: str) -> bool:
    return any(part.startswith('_') for part in name.split('/') if part)


def topic_list(args, session) -> int:
    """Print the topics (sorted, with ``-t`` their types); return 0."""
    session.spin_for(max(0.0, args.spin_time))
    topics = sorted((name, types) for name, types in session.node.get_topic_names_and_types()
                    if args.include_hidden_topics or not _hidden(name))
    if args.count_topics:
        print(len(topics))
        return 0
    for name, types in topics:
        print(f'{name} [{", ".join(types)}]' if args.show_types else name)
    return 0


def _endpoint_lines(info) -> List[str]:
    qos = info.qos_profile
    return [f'Node name: {info.node_name}', f'Node namespace: {info.node_namespace}',
            f'Topic type: {info.topic_type}',
            f'Endpoint type: {info.endpoint_type.name}',
            f'QoS profile: reliability {qos.reliability.name}, durability '
            f'{qos.durability.name}, history {qos.history.name}, depth {qos.depth}', '']


def topic_info(args, session) -> int:
    """Print the type and the publisher / subscription counts (``-v``: each endpoint)."""
    start = time.monotonic()
    topic = session.node.resolve_topic_name(args.topic)
    type_name = _types(session, topic, args.timeout)
    session.spin_for(max(0.0, start + args.spin_time - time.monotonic()))
    end = time.monotonic() + (1.0 if args.verbose else 0.0)
    while True:  # an endpoint's node name comes with its participant's discovery
        publishers = session.node.get_publishers_info_by_topic(topic)
        subscriptions = [s for s in session.node.get_subscriptions_info_by_topic(topic)
                         if s.node_name != session.node.get_name()]
        if time.monotonic() >= end or not any(
                e.node_name.startswith('_NODE_NAME_UNKNOWN') for e in publishers + subscriptions):
            break
        session.spin_once(0.05)
    print(f'Type: {type_name}')
    print(f'Publisher count: {len(publishers)}')
    if args.verbose:
        print()
        for info in publishers:
            print('\n'.join(_endpoint_lines(info)))
    print(f'Subscription count: {len(subscriptions)}')
    if args.verbose:
        print()
        for info in subscriptions:
            print('\n'.join(_endpoint_lines(info)))
    return 0


def _types(session, topic, timeout):
    """Return the type(s) of ``topic`` as text, waiting up to ``timeout`` s for it."""
    end = time.monotonic() + max(0.0, timeout)
    while True:
        types = dict(session.node.get_topic_names_and_types()).get(topic)
        if types:
            return ', '.join(types)
        if time.monotonic() >= end:
            raise ToolError(f'topic {topic!r} does not appear to be published yet (waited '
                            f'{timeout:g} s; ROS_DOMAIN_ID?)')
        session.spin_once(0.1)


class RateWindow:
    """Receive times of the last ``window`` messages; the rate and the gaps' statistics."""

    def __init__(self, window: int):
        """Keep at most ``window`` receive times."""
        self.times = collections.deque(maxlen=window)

    def add(self, stamp: float):
        """Note one message received at ``stamp`` (s, monotonic)."""
        self.times.append(stamp)

    def stats(self):
        """Return (rate Hz, min gap s, max gap s, std dev s, window) or None (< 2 messages)."""
        n = len(self.times)
        if n < 2:
            return None
        times = list(self.times)
        gaps = [b - a for a, b in zip(times, times[1:])]
        mean = (times[-1] - times[0]) / (n - 1)
        std = (sum((g - mean) ** 2 for g in gaps) / len(gaps)) ** 0.5
        return (1.0 / mean if mean > 0 else float('inf'), min(gaps), max(gaps), std, n)


def format_rate(stats) -> str:
    """Return ``ros2 topic hz``'s two lines for ``RateWindow.stats()``."""
    rate, low, high, std, n = stats
    return (f'average rate: {rate:.3f}\n\tmin: {low:.3f}s max: {high:.3f}s std dev: '
            f'{std:.5f}s window: {n}')


def topic_hz(args, session) -> int:
    """Print the receive rate every second until ``--duration`` or Ctrl-C; return 0."""
    topic = session.node.resolve_topic_name(args.topic)
    type_name = wait_for_types(session, [topic], args.timeout)[topic]
    window = RateWindow(args.window)
    session.node.create_subscription(message_class(type_name), topic,
                                     lambda _raw: window.add(time.monotonic()),
                                     subscriber_qos(session, topic, depth=1000), raw=True)
    start = last = time.monotonic()
    while args.duration <= 0 or time.monotonic() - start < args.duration:
        session.spin_once(0.05)
        if time.monotonic() - last >= 1.0:
            last = time.monotonic()
            stats = window.stats()
            print(format_rate(stats) if stats else 'no new messages', flush=True)
    stats = window.stats()
    print(format_rate(stats) if stats else 'no new messages', flush=True)
    return 0


def topic_type(args, session) -> int:
    """Print the type of the topic; return 0."""
    print(_types(session, session.node.resolve_topic_name(args.topic), args.timeout))
    return 0


def main(args: Optional[List[str]] = None) -> int:
    """Run ``topic``; return the exit code (0 done, 1 error, 2 usage, 130 Ctrl-C)."""
    tool_args, ros_args = split_ros_args(args)
    if tool_args[:1] == ['echo']:
        from nnftsmc_ros.tools import echo
        return echo.main(list(args if args is not None else sys.argv[1:])[1:])
    parsed = build_parser().parse_args(tool_args)
    run = {'list': topic_list, 'info': topic_info, 'hz': topic_hz, 'type': topic_type}
    return run_session_verb('topic', ros_args, run[parsed.verb], parsed)


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
