"""
Plot numeric fields of topics over time, live or from a bag; PNG when there is no display.

Usage::

    plot /joint_states/position[0] /reference/position[0]        # live window
    plot /joint_states/position --duration 5 --output q.png      # headless: 5 s, then PNG
    plot --bag runs/x/bag /joint_states/position[0] /reference/position[0] -o q1.png
    plot /controller/state/data[0] /effort_controller/commands/data

A spec is ``TOPIC/FIELD[INDEX]``: the longest topic of the graph (or bag) it starts with,
then a field path (``.`` or ``/`` between names).  A field that is an array of numbers
plots one line per element.  Time axis: the message's ``header.stamp`` when it has one,
else the receive time (live) or the log time (bag), in seconds from the first sample
(stamps below 1e8 s, i.e. sim time, are kept as they are).

Live with a display (``DISPLAY`` / ``WAYLAND_DISPLAY`` set, interactive matplotlib
backend) and no ``--output``: an animated window with the last ``--window`` seconds.
Otherwise collect for ``--duration`` seconds (live) or the whole bag and write a PNG
(``--output``, default ``plot.png``).
"""

import argparse
import collections
import os
import sys
import threading
import time
from typing import Dict, List, Optional, Tuple

from nnftsmc_ros.tools.fields import (
    extract, FieldError, numeric_values, parse_path, split_topic_field, stamp_seconds)
from nnftsmc_ros.tools.topics import (
    bag_topics, message_class, read_bag, RosSession, signals_raise, split_ros_args,
    subscriber_qos, ToolError, wait_for_types)

#: Stamps (s) below this are taken as sim time and not shifted to start at zero.
SIM_TIME_LIMIT = 1e8
#: matplotlib backends that cannot open a window.
NON_INTERACTIVE = ('agg', 'pdf', 'svg', 'ps', 'cairo', 'pgf', 'template')
#: Most samples kept per line in a live plot.
MAX_POINTS = 200000


class Spec:
    """One requested plot: a topic, a field path and its label."""

    def __init__(self, text: str, topic: str, field: str):
        """Parse the field path (raises FieldError)."""
        self.text = text
        self.topic = topic
        self.field = field
        self.path = parse_path(field)
        self.label = topic + ('/' + field if field else '')


class Series:
    """Samples of the lines of all specs: label -> (times, values), thread-safe appends."""

    def __init__(self, specs: List[Spec], time_source: str = 'auto',
                 max_points: Optional[int] = None):
        """Create empty lines; ``time_source``: auto | header | receive."""
        self.specs = specs
        self.time_source = time_source
        self.max_points = max_points
        self.lines: Dict[str, Tuple[collections.deque, collections.deque]] = {}
        self.kinds: Dict[str, str] = {}
        self.lock = threading.Lock()
        self.error: Optional[Exception] = None
        self.count = 0

    def add(self, topic: str, msg, receive_time: float):
        """Add the values the specs of ``topic`` select in ``msg`` (raises FieldError)."""
        stamp = stamp_seconds(msg) if self.time_source != 'receive' else None
        if stamp is None and self.time_source == 'header':
            raise FieldError(f'{topic!r} has no header.stamp; use --time receive')
        t = receive_time if stamp is None else stamp
        kind = 'receive' if stamp is None else 'header'
        with self.lock:
            self.count += 1
            for spec in self.specs:
                if spec.topic != topic:
                    continue
                try:
                    values = numeric_values(extract(msg, spec.path), spec.label)
                except FieldError as err:
                    raise FieldError(f'{spec.text}: {err}') from None
                for label, value in values:
                    line = self.lines.get(label)
                    if line is None:
                        line = (collections.deque(maxlen=self.max_points),
                                collections.deque(maxlen=self.max_points))
                        self.lines[label] = line
                        self.kinds[label] = kind
                    line[0].append(t)
                    line[1].append(value)

    def snapshot(self) -> Dict[str, Tuple[List[float], List[float]]]:
        """
        Return label -> (times s, values), times shifted per time kind.

        Times of one kind (header stamps, receive times) share one origin: the earliest
        sample of that kind, except sim-time stamps (< 1e8 s), which are kept.
        """
        with self.lock:
            data = {k: (list(t), list(v)) for k, (t, v) in self.lines.items()}
            kinds = dict(self.kinds)
        origins = {}
        for label, (times, _values) in data.items():
            if times:
                kind = kinds[label]
                origins[kind] = min(origins.get(kind, times[0]), min(times))
        result = {}
        for label, (times, values) in data.items():
            origin = origins.get(kinds[label], 0.0)
            if kinds[label] == 'header' and origin < SIM_TIME_LIMIT:
                origin = 0.0
            result[label] = ([x - origin for x in times], values)
        return result

    def xlabel(self) -> str:
        """Return the time axis label naming the time source(s)."""
        kinds = set(self.kinds.values())
        if kinds == {'header'}:
            return 'time [s] (header.stamp)'
        if kinds == {'receive'}:
            return 'time [s] (receive / log time)'
        return 'time [s] (header.stamp where present, else receive / log time)'


def has_display() -> bool:
    """
    Return whether an interactive plot window can be opened.

    Needs ``DISPLAY`` or ``WAYLAND_DISPLAY`` and an interactive matplotlib backend (an X
    display that cannot be reached makes matplotlib fall back to Agg: no window then).
    """
    if not (os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')):
        return False
    if os.environ.get('MPLBACKEND', '').lower() in NON_INTERACTIVE:
        return False
    try:
        import matplotlib.pyplot as plt
        backend = plt.get_backend().lower()
    except Exception:  # noqa: B902 - any backend failure means: no window
        return False
    return backend not in NON_INTERACTIVE and 'inline' not in backend


def draw(axes, series: Series, title: str, window: float = 0.0):
    """
    Draw the current samples of ``series`` on ``axes`` (cleared first).

    ``window`` > 0: only the last ``window`` seconds (the live view), x axis at least that
    wide.
    """
    data = series.snapshot()
    right = max((t[-1] for t, _v in data.values() if t), default=0.0)
    left = right - window if window > 0 else None
    axes.clear()
    for label, (times, values) in sorted(data.items()):
        if left is not None:
            first = next((i for i, t in enumerate(times) if t >= left), len(times))
            times, values = times[first:], values[first:]
        axes.plot(times, values, label=label, linewidth=1.0)
    axes.set_xlabel(series.xlabel())
    axes.grid(True, alpha=0.3)
    if data:
        axes.legend(loc='best', fontsize='small')
    if title:
        axes.set_title(title)
    if left is not None:
        axes.set_xlim(max(0.0, left), max(right, window))


def write_png(series: Series, output: str, title: str) -> str:
    """Write the samples of ``series`` as a PNG; return its path."""
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(figsize=(10, 5))
    try:
        draw(axes, series, title)
        figure.tight_layout()
        directory = os.path.dirname(os.path.abspath(output))
        os.makedirs(directory, exist_ok=True)
        figure.savefig(output, dpi=100)
    finally:
        plt.close(figure)
    return os.path.abspath(output)


def resolve_specs(texts: List[str], topics: List[str]) -> List[Spec]:
    """Split every spec into topic and field against the known topics."""
    specs = []
    for text in texts:
        topic, field = split_topic_field(text, topics)
        specs.append(Spec(text, topic, field))
    return specs


def _guess_topics(texts: List[str]) -> List[str]:
    """Return every prefix ``/a``, ``/a/b``, ... of the specs (topic candidates)."""
    candidates = set()
    for text in texts:
        text = text if text.startswith('/') else '/' + text
        parts = text.split('[', 1)[0].split('.', 1)[0].strip('/').split('/')
        for i in range(1, len(parts) + 1):
            candidates.add('/' + '/'.join(parts[:i]))
    return sorted(candidates)


def collect_bag(args) -> Series:
    """Read the specs' topics from the bag into a Series."""
    topics = bag_topics(args.bag)
    series = Series(resolve_specs(args.specs, list(topics)), args.time)
    wanted = sorted({s.topic for s in series.specs})
    origin = None
    for topic, msg, log_time in read_bag(args.bag, wanted):
        # Log times are ~1.7e18 ns: subtract in integers, a float keeps only ~0.2 us there.
        origin = log_time if origin is None else origin
        series.add(topic, msg, (log_time - origin) * 1e-9)
    if not series.count:
        raise ToolError(f'bag {args.bag!r} has no messages on {", ".join(wanted)}')
    return series


class LiveCollector:
    """Subscriptions that feed a Series from a RosSession."""

    def __init__(self, session: RosSession, args):
        """Find the topics of the specs in the graph and subscribe to them."""
        self.session = session
        node = session.node
        names = [node.resolve_topic_name(t) for t in _guess_topics(args.specs)]
        end = time.monotonic() + args.timeout
        # Wait until, for every spec, some prefix of it is a topic of the graph.
        while True:
            graph = dict(node.get_topic_names_and_types())
            try:
                specs = resolve_specs(args.specs, [n for n in names if n in graph])
                break
            except FieldError:
                if time.monotonic() >= end or not session.ok():
                    missing = [s for s in args.specs if not any(
                        (s if s.startswith('/') else '/' + s).startswith(n) for n in graph)]
                    raise ToolError(
                        f'no topic of {missing[0] if missing else args.specs[0]!r} appeared '
                        f'within {args.timeout:g} s; topics seen: '
                        f'{", ".join(sorted(graph)) or "none"}') from None
                session.spin_once(0.1)
        self.series = Series(specs, args.time, MAX_POINTS)
        topics = sorted({s.topic for s in specs})
        types = wait_for_types(session, topics, args.timeout)
        self.start = time.monotonic()
        for topic in topics:
            klass = message_class(types[topic])
            node.create_subscription(klass, topic, self._callback(topic),
                                     subscriber_qos(session, topic, depth=1000))

    def _callback(self, topic: str):
        series = self.series

        def callback(msg):
            if series.error is not None:
                return
            try:
                series.add(topic, msg, time.time())
            except FieldError as err:
                series.error = err
        return callback

    def check(self):
        """Raise the first field error a callback met."""
        if self.series.error is not None:
            raise self.series.error


def live_window(collector: LiveCollector, args):
    """Show an animated plot until the window is closed; spins ROS in a thread."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation
    session = collector.session
    stop = threading.Event()

    def spin():
        while not stop.is_set() and session.ok():
            session.spin_once(0.05)

    thread = threading.Thread(target=spin, name='plot-spin', daemon=True)
    thread.start()
    figure, axes = plt.subplots(figsize=(10, 5))
    title = args.title or ' '.join(args.specs)

    def update(_frame):
        collector.check()
        draw(axes, collector.series, title, args.window)
        return []

    animation = FuncAnimation(figure, update, interval=200, cache_frame_data=False)
    try:
        plt.show()
    finally:
        stop.set()
        thread.join(timeout=2.0)
        del animation


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser of ``plot``."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    parser = argparse.ArgumentParser(
        prog='plot', description='Plot numeric topic fields over time, live or from a bag.')
    parser.formatter_class = HelpFormatter
    parser.add_argument('specs', nargs='+', metavar='TOPIC/FIELD[INDEX]',
                        help='e.g. /joint_states/position[0] /reference/position[0]')
    parser.add_argument('--bag', default=None, metavar='PATH',
                        help='plot from this rosbag2 MCAP bag (directory or .mcap)')
    parser.add_argument('-o', '--output', default=None, metavar='FILE.png',
                        help='write a PNG (default plot.png when there is no display)')
    parser.add_argument('--duration', type=float, default=10.0, metavar='S',
                        help='live without a window: seconds to collect (default 10)')
    parser.add_argument('--window', type=float, default=10.0, metavar='S',
                        help='live window: seconds shown (0: all; default 10)')
    parser.add_argument('--timeout', type=float, default=10.0, metavar='S',
                        help='seconds to wait for the topics to appear (default 10)')
    parser.add_argument('--time', choices=('auto', 'header', 'receive'), default='auto',
                        help='time axis: header.stamp when present (auto), always '
                        'header.stamp, or receive / log time')
    parser.add_argument('--title', default='', help='plot title')
    return parser


def run(args, ros_args: List[str]) -> int:
    """Collect and plot as the arguments ask; return the exit code."""
    headless = bool(args.output) or not has_display()
    output = args.output or 'plot.png'
    title = args.title or ' '.join(args.specs)
    if args.bag:
        series = collect_bag(args)
        if headless:
            print(f'plot: wrote {write_png(series, output, title)} '
                  f'({series.count} messages)')
            return 0
        import matplotlib.pyplot as plt
        figure, axes = plt.subplots(figsize=(10, 5))
        draw(axes, series, title)
        plt.show()
        return 0
    with RosSession('plot', ros_args) as session:
        collector = LiveCollector(session, args)
        if not headless:
            live_window(collector, args)
            return 0
        sys.stderr.write(f'plot: collecting for {args.duration:g} s ...\n')
        try:
            end = time.monotonic() + args.duration
            while session.ok() and time.monotonic() < end:
                session.spin_once(0.05)
                collector.check()
        except KeyboardInterrupt:
            sys.stderr.write('plot: interrupted; writing what was collected\n')
        series = collector.series
        if not series.count:
            topics = ', '.join(sorted({s.topic for s in series.specs}))
            raise ToolError(f'no message received on {topics} in {args.duration:g} s')
        print(f'plot: wrote {write_png(series, output, title)} ({series.count} messages)')
    return 0


def main(args: Optional[List[str]] = None) -> int:
    """Run ``plot``; return the exit code (0 done, 1 error, 2 usage)."""
    tool_args, ros_args = split_ros_args(args)
    parsed = build_parser().parse_args(tool_args)
    try:
        with signals_raise():
            return run(parsed, ros_args)
    except KeyboardInterrupt:
        return 0
    except (ToolError, FieldError) as err:
        sys.stderr.write(f'plot: error: {err}\n')
        return 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
