"""
Print the messages of a topic, like ``ros2 topic echo``, live or from a bag.

Usage::

    echo /joint_states                      # every message, YAML, '---' between them
    echo /joint_states --once --field position
    echo /controller/state --field data[0] --count 10
    echo /joint_states --bag runs/x/bag --field header.stamp
    echo /effort_controller/commands --type std_msgs/msg/Float64MultiArray

The type is looked up in the graph (waiting up to ``--timeout`` s for the topic) unless
``--type`` gives it; from a bag it is the recorded type.  ``--field`` selects a nested
field (``a.b[2]``); a field that does not exist is an error listing the available ones.
Exit code 0 after ``--once`` / ``--count`` / the end of the bag, 1 on an error, 130 on
Ctrl-C (SIGINT or SIGTERM; ``nnftsmc_ros.tools.topics.signals_raise``).
"""

import argparse
import os
import sys
from typing import List, Optional

from nnftsmc_ros.tools.fields import extract, FieldError, parse_path, to_yaml
from nnftsmc_ros.tools.topics import (
    message_class, read_bag, RosSession, signals_raise, split_ros_args, subscriber_qos,
    ToolError, wait_for_types)


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``echo``."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(
        prog='echo', description='Print the messages of a topic (live or from a bag), '
        'like ros2 topic echo.')
    parser.formatter_class = HelpFormatter
    parser.add_argument('topic', help='topic name, e.g. /joint_states')
    parser.add_argument('--type', dest='msg_type', default=None,
                        help='message type pkg/msg/Type (default: from the graph / bag)')
    parser.add_argument('--once', action='store_true', help='print one message and exit')
    parser.add_argument('--count', type=int, default=0, metavar='N',
                        help='exit after N messages (0: no limit)')
    parser.add_argument('--field', default='', metavar='PATH',
                        help='print only this field, e.g. position, header.stamp.sec, data[0]')
    parser.add_argument('--bag', default=None, metavar='PATH',
                        help='read the topic from this rosbag2 MCAP bag (dir or .mcap)')
    parser.add_argument('--timeout', type=float, default=10.0, metavar='S',
                        help='seconds to wait for the topic to appear (default 10)')
    parser.add_argument('--no-arr', action='store_true', help="don't print array contents")
    parser.add_argument('--flow-style', action='store_true',
                        help='print nested values on one line')
    parser.add_argument('--no-separator', action='store_true',
                        help="don't print '---' after each message")
    return parser


class Printer:
    """Format messages (or one of their fields) and count them."""

    def __init__(self, field: str, limit: int, no_arr: bool, flow: bool, separator: bool,
                 out=None):
        """Parse the field path now, so a syntax error is reported before any wait."""
        self.path = parse_path(field)
        self.field = field
        self.limit = limit
        self.no_arr = no_arr
        self.flow = flow
        self.separator = separator
        self.out = out or sys.stdout
        self.count = 0

    def done(self) -> bool:
        """Return whether enough messages were printed."""
        return self.limit > 0 and self.count >= self.limit

    def __call__(self, msg):
        """Print one message; raise FieldError when the field does not match it."""
        if self.done():
            return
        value = extract(msg, self.path)
        text = to_yaml(value, no_arrays=self.no_arr, flow=self.flow)
        self.out.write(text + ('\n---\n' if self.separator else '\n'))
        self.out.flush()
        self.count += 1


def echo_bag(args, printer: Printer) -> int:
    """Print the messages of ``args.topic`` from ``args.bag``; return the exit code."""
    types = {args.topic: args.msg_type} if args.msg_type else None
    for _topic, msg, _log_time in read_bag(args.bag, [args.topic], types):
        printer(msg)
        if printer.done():
            break
    return 0


def echo_live(args, printer: Printer, ros_args: List[str]) -> int:
    """Subscribe to ``args.topic`` and print until the count is reached or interrupted."""
    topic = args.topic
    with RosSession('echo', ros_args) as session:
        topic = session.node.resolve_topic_name(topic)
        given = {topic: args.msg_type} if args.msg_type else None
        type_name = wait_for_types(session, [topic], args.timeout, given)[topic]
        klass = message_class(type_name)
        errors = []

        def callback(msg):
            try:
                printer(msg)
            except FieldError as err:
                errors.append(err)

        session.node.create_subscription(klass, topic, callback,
                                         subscriber_qos(session, topic))
        while session.ok() and not printer.done() and not errors:
            session.spin_once(0.1)
        if errors:
            raise errors[0]
    return 0


def main(args: Optional[List[str]] = None) -> int:
    """Run ``echo``; return the exit code (0 done, 1 error, 2 usage, 130 interrupted)."""
    tool_args, ros_args = split_ros_args(args)
    parsed = build_parser().parse_args(tool_args)
    limit = 1 if parsed.once else max(0, parsed.count)
    if parsed.bag and not parsed.topic.startswith('/'):
        parsed.topic = '/' + parsed.topic
    try:
        printer = Printer(parsed.field, limit, parsed.no_arr, parsed.flow_style,
                          not parsed.no_separator)
        with signals_raise():
            if parsed.bag:
                return echo_bag(parsed, printer)
            return echo_live(parsed, printer, ros_args)
    except KeyboardInterrupt:
        sys.stderr.write('echo: interrupted\n')
        return 130
    except BrokenPipeError:
        # e.g. `echo /joint_states | head`: stop quietly, without a second error at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except (ToolError, FieldError) as err:
        sys.stderr.write(f'echo: error: {err}\n')
        return 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
