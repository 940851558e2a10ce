"""
Plot numeric fields of topics over time, live or from a bag; PNG when there is no display.

Usage::

    plot /joint_states/position[0] /reference/position[0]        # live window
    plot /joint_states/position --duration 5 --output q.png      # headless: 5 s, then PNG
    plot --bag runs/x/bag /joint_states/position[0] /reference/position[0] -o q1.png
    plot /controller/state/data[0] /effort_controller/commands/data
    plot --bag runs/x/bag /joint_states/effort /effort_controller/commands/data --subplots

A spec is ``TOPIC/FIELD[INDEX]``: the longest topic of the graph (or bag) it starts with,
then a field path (``.`` or ``/`` between names).  A field that is an array of numbers
plots one line per element.  The y-axis names the field path and, for the arm's topics, its
unit (:func:`unit_of`); ``--subplots`` draws one panel per line.

One time base for every line (``--time``):

- ``sim``: sim time for every line; a message without a header gets the latest sim time seen
  before it (``/clock`` or a plotted header), which in lockstep is the tick it answers;
- ``auto`` (default): ``header.stamp`` when every plotted topic has a header, else ``sim``
  when a sim time is known (a plotted header or ``/clock``), else receive / log time: so
  ``/joint_states/effort`` and ``/effort_controller/commands/data`` share one axis;
- ``receive``: receive (live) or log (bag) time for every line;
- ``header``: ``header.stamp`` (an error for a topic without one).

Times are in seconds from the first sample; stamps below 1e8 s (sim time) are kept as they
are.  Sim time that restarts (``bringup --loop`` resets each episode to t = 0) does not
overlay the episodes: each one is put after the one before (episodes end to end, a dotted
line at each reset, the lines broken there), so no line joins the end of an episode back to
its start.  Arrays whose ``layout`` names their entries (``/controller/state``: ``k, t,
s1, ...``) are labelled by name (``/controller/state/e1_1``), not by index.

Live with a display (``DISPLAY`` / ``WAYLAND_DISPLAY`` set, interactive matplotlib
backend) and no ``--output``: an animated window with the last ``--window`` seconds.
Otherwise collect for ``--duration`` seconds (live) or the whole bag and write a PNG
(``--output``, default ``runs/plot.png``).
"""

import argparse
import collections
import math
import os
import re
import sys
import textwrap
import threading
import time
from typing import Dict, List, Optional, Tuple

from nnftsmc_ros.names import (
    CLOCK_TOPIC, COMMANDS_TOPIC, CONTROLLER_STATE_TOPIC, JOINT_STATES_TOPIC, REFERENCE_TOPIC)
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
#: Time bases of ``--time``.
TIME_BASES = ('auto', 'receive', 'header', 'sim')
#: Units of the arm's topic fields (topic, field) -> unit; index-wise for /controller/state.
UNITS = {
    (JOINT_STATES_TOPIC, 'position'): 'rad', (JOINT_STATES_TOPIC, 'velocity'): 'rad/s',
    (JOINT_STATES_TOPIC, 'effort'): 'N m', (REFERENCE_TOPIC, 'position'): 'rad',
    (REFERENCE_TOPIC, 'velocity'): 'rad/s', (COMMANDS_TOPIC, 'data'): 'N m',
}
#: Where the PNG goes without ``--output``.
DEFAULT_OUTPUT = os.path.join('runs', 'plot.png')
#: s; a topic's stamp going back by more than this is a reset (a new episode).
RESET_BACK = 1e-6
#: An element of an array field by index: ``data[4]``, ``data/4``, ``data.4``.
_ELEMENT = re.compile(r'(?P<field>[A-Za-z_][\w]*)(?:\[(?P<a>-?\d+)\]|[./](?P<b>-?\d+))$')
#: /controller/state data[i]: k, t, s1, s2, e1_1, e1_2, e2_1, e2_2, a1, a2, version, compute.
CONTROLLER_STATE_UNITS = ('', 's', '', '', 'rad', 'rad', 'rad/s', 'rad/s', 'N m', 'N m', '',
                          'us')


def unit_of(topic: str, field: str) -> str:
    """
    Return the unit of ``field`` (``position[0]``, ``data/3``...) of ``topic``, '' if unknown.

    Known: the arm's topics (names from :mod:`nnftsmc_ros.names`, also under a namespace)
    and ``header.stamp.*`` (s).
    """
    tokens = [t for t in field.replace('/', '.').replace('[', '.').replace(']', '')
              .split('.') if t]
    names = [t for t in tokens if not t.lstrip('-').isdigit()]
    index = next((int(t) for t in tokens if t.lstrip('-').isdigit()), None)
    if names[:2] == ['header', 'stamp']:
        return 's'
    for (known, name), unit in UNITS.items():
        if (topic == known or topic.endswith(known)) and names == [name]:
            return unit
    state = topic == CONTROLLER_STATE_TOPIC or topic.endswith(CONTROLLER_STATE_TOPIC)
    if state and names == ['data'] and index is not None and (
            -len(CONTROLLER_STATE_UNITS) <= index < len(CONTROLLER_STATE_UNITS)):
        return CONTROLLER_STATE_UNITS[index]
    return ''


def layout_name(msg, field: str) -> Optional[str]:
    """
    Return the name of element ``field`` (``data[4]``) from the message's layout, or None.

    A ``*MultiArray`` whose ``layout.dim[0].label`` lists one comma-separated name per
    element of ``data`` (the controller's ``~/state``: ``k,t,s1,...``) names them.
    """
    match = _ELEMENT.fullmatch(field)
    dims = getattr(getattr(msg, 'layout', None), 'dim', None)
    if not match or match.group('field') != 'data' or not dims:
        return None
    names = [n.strip() for n in str(dims[0].label).split(',')]
    size = len(getattr(msg, 'data', ()))
    index = int(match.group('a') if match.group('a') is not None else match.group('b'))
    if len(names) != size or not all(names) or not -size <= index < size:
        return None
    return names[index]


class Episodes:
    """
    Sim time that restarts (a reset) laid end to end, one offset per episode.

    Each topic's stamps are its own clock: one going back by more than :data:`RESET_BACK`
    starts that topic's next episode.  Episode e is shifted so that it starts where episode
    e - 1 ended (the latest stamp any topic had in it).
    """

    def __init__(self):
        """No episode seen yet."""
        self.last: Dict[str, float] = {}
        self.index: Dict[str, int] = {}
        self.first: List[float] = []
        self.end: List[float] = []

    def note(self, source: str, stamp: float) -> int:
        """Note a stamp (s) of ``source`` (a topic); return its episode index."""
        episode = self.index.get(source, 0)
        last = self.last.get(source)
        if last is not None and stamp < last - RESET_BACK:
            episode += 1
            self.index[source] = episode
        self.last[source] = stamp
        while len(self.end) <= episode:
            self.first.append(stamp)
            self.end.append(stamp)
        self.first[episode] = min(self.first[episode], stamp)
        self.end[episode] = max(self.end[episode], stamp)
        return episode

    def offsets(self) -> List[float]:
        """Return the shift (s) of each episode."""
        result = [0.0]
        for e in range(1, len(self.end)):
            result.append(result[-1] + self.end[e - 1] - self.first[e])
        return result

    @property
    def count(self) -> int:
        """Return the number of episodes seen."""
        return len(self.end)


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
    """
    Samples of the lines of all specs, thread-safe appends.

    Each sample keeps its receive (or log) time and its header stamp (None without a
    header); :meth:`snapshot` puts every line on the one time base of ``time_source``.
    """

    def __init__(self, specs: List[Spec], time_source: str = 'auto',
                 max_points: Optional[int] = None):
        """Create empty lines; ``time_source``: one of :data:`TIME_BASES`."""
        if time_source not in TIME_BASES:
            raise FieldError(f'time base {time_source!r} is not one of {", ".join(TIME_BASES)}')
        self.specs = specs
        self.time_source = time_source
        self.max_points = max_points
        self.lines: Dict[str, Tuple[collections.deque, ...]] = {}
        self.units: Dict[str, str] = {}
        self.order: Dict[str, Tuple[int, int]] = {}
        self.topic_of: Dict[str, str] = {}
        self.headerless = set()
        self.lock = threading.Lock()
        self.error: Optional[Exception] = None
        self.count = 0
        self.sim_time: Optional[float] = None
        self.sim_episode = 0
        self.episodes = Episodes()
        self.names: Dict[str, str] = {}
        self.resets: List[float] = []
        self.base = 'receive' if time_source == 'receive' else 'header'

    def _note_sim(self, source: str, stamp: float) -> int:
        """Note a sim time of ``source``; keep the latest (episode, time); return its episode."""
        episode = self.episodes.note(source, stamp)
        if self.sim_time is None or (episode, stamp) >= (self.sim_episode, self.sim_time):
            self.sim_time, self.sim_episode = stamp, episode
        return episode

    def add_clock(self, sim_time: float):
        """Note the latest sim time (a /clock message) for ``--time sim``."""
        with self.lock:
            self._note_sim(CLOCK_TOPIC, sim_time)

    def add(self, topic: str, msg, receive_time: float):
        """Add the values the specs of ``topic`` select in ``msg`` (raises FieldError)."""
        stamp = stamp_seconds(msg)
        if stamp is None and self.time_source == 'header':
            raise FieldError(f'{topic!r} has no header.stamp; use --time receive or --time sim')
        with self.lock:
            self.count += 1
            episode = None if stamp is None else self._note_sim(topic, stamp)
            sim = stamp if stamp is not None else self.sim_time
            sim_episode = episode if stamp is not None else self.sim_episode
            if stamp is None:
                self.headerless.add(topic)
            for number, spec in enumerate(self.specs):
                if spec.topic != topic:
                    continue
                try:
                    values = numeric_values(extract(msg, spec.path), spec.label)
                except FieldError as err:
                    raise FieldError(f'{spec.text}: {err}') from None
                for element, (label, value) in enumerate(values):
                    line = self.lines.get(label)
                    if line is None:
                        line = tuple(collections.deque(maxlen=self.max_points)
                                     for _ in range(6))
                        self.lines[label] = line
                        self.order[label] = (number, element)
                        self.topic_of[label] = topic
                        field = label[len(topic) + 1:]
                        self.units[label] = unit_of(topic, field)
                        name = layout_name(msg, field)
                        self.names[label] = f'{topic}/{name}' if name else label
                    line[0].append(receive_time)
                    line[1].append(stamp)
                    line[2].append(sim)
                    line[3].append(value)
                    line[4].append(episode)
                    line[5].append(sim_episode)

    def labels(self) -> List[str]:
        """Return the line labels in the order of the specs (then of the array elements)."""
        with self.lock:
            return sorted(self.lines, key=lambda label: (self.order[label], label))

    def _base(self) -> str:
        if self.time_source != 'auto':
            return self.time_source
        if not self.headerless:
            return 'header'
        return 'receive' if self.sim_time is None else 'sim'

    def snapshot(self) -> Dict[str, Tuple[List[float], List[float]]]:
        """
        Return label -> (times s, values), every line on the one time base.

        Receive / log times start at the earliest sample of all lines; header stamps and sim
        times too, except sim-time stamps (< 1e8 s), which are kept.  With ``sim``, samples
        before the first sim time is known are left out.
        """
        with self.lock:
            base = self._base()
            column = {'receive': 0, 'header': 1, 'sim': 2}[base]
            offsets = self.episodes.offsets() if base != 'receive' else [0.0]
            data = {}
            for label, line in self.lines.items():
                times, values, previous = [], [], None
                episodes = line[4 if base == 'header' else 5] if base != 'receive' else ()
                for t, v, e in zip(line[column], line[3], episodes or [None] * len(line[3])):
                    if t is None:
                        continue
                    e = e or 0
                    if previous is not None and e != previous:
                        times.append(t + offsets[e])  # break the line at a reset
                        values.append(math.nan)
                    times.append(t + offsets[e])
                    values.append(v)
                    previous = e
                data[label] = (times, values)
            self.base = base
            starts = [self.episodes.first[e] + offsets[e] for e in range(1, len(offsets))]
        firsts = [times[0] for times, _v in data.values() if times]
        origin = min(firsts) if firsts else 0.0
        if base != 'receive' and origin < SIM_TIME_LIMIT:
            origin = 0.0
        self.resets = [x - origin for x in starts]
        return {label: ([x - origin for x in times], values)
                for label, (times, values) in data.items()}

    def xlabel(self) -> str:
        """Return the time axis label naming the time base."""
        base = self._base()
        n = self.episodes.count
        joined = (f'; {n} episodes end to end' if n > 1 and base != 'receive'
                  else '')
        if base == 'header':
            return f'time [s] (header.stamp{joined})'
        if base == 'sim':
            with self.lock:
                headerless = ', '.join(sorted(self.headerless))
            return (f'sim time [s] (header.stamp; {headerless or "headerless topics"}: '
                    f'the latest sim time before each message{joined})')
        return 'time [s] (receive / log time)'

    def ylabel(self, labels: Optional[List[str]] = None) -> str:
        """Return a y-axis label for ``labels`` (default all): field path(s) and unit."""
        labels = sorted(self.lines) if labels is None else labels
        units = sorted({self.units.get(label, '') for label in labels})
        unit = f' [{units[0]}]' if len(units) == 1 and units[0] else (
            ' [' + ', '.join(u for u in units if u) + ']' if any(units) else '')
        fields = []
        for label in labels:
            topic = self.topic_of.get(label, '')
            named = self.names.get(label, label)
            field = named[len(topic) + 1:] if topic else named
            field = field.split('[', 1)[0] if len(labels) > 1 else field
            if field not in fields:
                fields.append(field)
        text = ', '.join(fields) if len(fields) <= 3 else 'value'
        return (text or 'value') + unit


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


def draw(axes, series: Series, title: str, window: float = 0.0,
         labels: Optional[List[str]] = None, data=None):
    """
    Draw the current samples of ``series`` on ``axes`` (cleared first).

    ``labels``: only these lines (default all); ``data``: a snapshot already taken.
    ``window`` > 0: only the last ``window`` seconds (the live view), x axis at least that
    wide.  The legend goes outside the data, to the right of the axes.
    """
    data = series.snapshot() if data is None else data
    right = max((t[-1] for t, _v in data.values() if t), default=0.0)
    left = right - window if window > 0 else None
    axes.clear()
    every = [label for label in series.labels() if label in data]
    chosen = every if labels is None else labels
    for label in chosen:
        times, values = data.get(label, ([], []))
        if left is not None:
            first = next((i for i, t in enumerate(times) if t >= left), len(times))
            times, values = times[first:], values[first:]
        colour = f'C{every.index(label) % 10}' if label in every else None
        axes.plot(times, values, label=series.names.get(label, label), linewidth=1.0,
                  color=colour)
    for reset in series.resets:
        if left is None or reset >= left:
            axes.axvline(reset, color='0.5', linestyle=':', linewidth=0.8)
    axes.set_xlabel(series.xlabel())
    axes.set_ylabel(series.ylabel(chosen))
    axes.grid(True, alpha=0.3)
    if len(chosen) > 1 or (chosen and labels is None):
        axes.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize='small',
                    borderaxespad=0.0)
    elif chosen:
        axes.set_title(series.names.get(chosen[0], chosen[0]), loc='left', fontsize='small')
    if title:
        axes.set_title(textwrap.shorten(title, 110, placeholder=' ...'))
    if left is not None:
        axes.set_xlim(max(0.0, left), max(right, window))


def draw_figure(figure, series: Series, title: str, window: float = 0.0,
                subplots: bool = False):
    """
    Draw ``series`` into ``figure`` (cleared first); return its axes.

    One panel for all lines, or with ``subplots`` one panel per line (shared time axis,
    each with its own y-label).
    """
    data = series.snapshot()
    labels = [label for label in series.labels() if label in data]
    figure.clear()
    if not subplots or len(labels) <= 1:
        axes = [figure.add_subplot(1, 1, 1)]
        draw(axes[0], series, title, window, data=data)
        return axes
    panels = figure.subplots(len(labels), 1, sharex=True, squeeze=False)[:, 0]
    for k, (ax, label) in enumerate(zip(panels, labels)):
        draw(ax, series, '', window, labels=[label], data=data)
        ax.set_ylabel(series.ylabel([label]), fontsize='small')
        if k < len(labels) - 1:
            ax.set_xlabel('')
    if title:
        figure.suptitle(textwrap.shorten(title, 110, placeholder=' ...'))
    return list(panels)


def _figure_size(series: Series, subplots: bool):
    n = len(series.lines) if subplots else 1
    return (10, 5) if n <= 1 else (10, min(2.0 + 1.6 * n, 40.0))


def write_png(series: Series, output: str, title: str, subplots: bool = False) -> str:
    """Write the samples of ``series`` as a PNG; return its path."""
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    figure = plt.figure(figsize=_figure_size(series, subplots), layout='constrained')
    try:
        draw_figure(figure, series, title, subplots=subplots)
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
    clock = _clock_topic(series, topics)
    origin = None
    for topic, msg, log_time in read_bag(args.bag, sorted(set(wanted) | {clock} - {None})):
        if topic == clock and topic not in wanted:
            series.add_clock(_clock_seconds(msg))
            continue
        # Log times are ~1.7e18 ns: subtract in integers, a float keeps only ~0.2 us there.
        origin = log_time if origin is None else origin
        series.add(topic, msg, (log_time - origin) * 1e-9)
    if not series.count:
        raise ToolError(f'bag {args.bag!r} has no messages on {", ".join(wanted)}')
    return series


def _clock_topic(series: Series, topics) -> Optional[str]:
    """Return the /clock topic to read along for sim time (None if not needed or absent)."""
    if series.time_source not in ('sim', 'auto'):
        return None
    return next((t for t in sorted(topics) if t == CLOCK_TOPIC or t.endswith(CLOCK_TOPIC)),
                None)


def _clock_seconds(msg) -> float:
    stamp = msg.clock
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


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
        clock = _clock_topic(self.series, graph)
        if clock is not None and clock not in topics:
            from rosgraph_msgs.msg import Clock
            node.create_subscription(Clock, clock,
                                     lambda msg: self.series.add_clock(_clock_seconds(msg)),
                                     subscriber_qos(session, clock, depth=1000))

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
    figure = plt.figure(figsize=(10, 5 if not args.subplots else 8), layout='constrained')
    title = args.title or ' '.join(args.specs)

    def update(_frame):
        collector.check()
        draw_figure(figure, collector.series, title, args.window, args.subplots)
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
                        help=f'write a PNG (default {DEFAULT_OUTPUT} when there is no '
                        'display)')
    parser.add_argument('--duration', type=float, default=10.0, metavar='S',
                        help='live without a window: seconds to collect (default 10)')
    parser.add_argument('--window', type=float, default=10.0, metavar='S',
                        help='live window: seconds shown (0: all; default 10)')
    parser.add_argument('--timeout', type=float, default=10.0, metavar='S',
                        help='seconds to wait for the topics to appear (default 10)')
    parser.add_argument('--time', choices=TIME_BASES, default='auto',
                        help='one time base for every line: auto (header.stamp if every '
                        'topic has one, else sim, else receive); receive / log time; '
                        'header.stamp; sim (headerless messages: the latest sim time seen, '
                        'from a header or /clock)')
    parser.add_argument('--subplots', action='store_true', help='one panel per line')
    parser.add_argument('--title', default='', help='plot title')
    return parser


def run(args, ros_args: List[str]) -> int:
    """Collect and plot as the arguments ask; return the exit code."""
    headless = bool(args.output) or not has_display()
    output = args.output or DEFAULT_OUTPUT
    title = args.title or ' '.join(args.specs)
    if args.bag:
        series = collect_bag(args)
        if headless:
            print(f'plot: wrote {write_png(series, output, title, args.subplots)} '
                  f'({series.count} messages)')
            return 0
        import matplotlib.pyplot as plt
        figure = plt.figure(figsize=_figure_size(series, args.subplots), layout='constrained')
        draw_figure(figure, series, title, subplots=args.subplots)
        plt.show()
        return 0
    with RosSession('plot', ros_args) as session:
        collector = LiveCollector(session, args)
        if not headless:
            live_window(collector, args)
            return 0
        sys.stderr.write(f'plot: collecting for {args.duration:g} s ...\n')
        interrupted = False
        try:
            end = time.monotonic() + args.duration
            while session.ok() and time.monotonic() < end:
                session.spin_once(0.05)
                collector.check()
        except KeyboardInterrupt:
            sys.stderr.write('plot: interrupted; writing what was collected\n')
            interrupted = True
        series = collector.series
        if not series.count:
            topics = ', '.join(sorted({s.topic for s in series.specs}))
            raise ToolError(f'no message received on {topics} in {args.duration:g} s')
        print(f'plot: wrote {write_png(series, output, title, args.subplots)} '
              f'({series.count} messages)')
    return 130 if interrupted else 0


def main(args: Optional[List[str]] = None) -> int:
    """Run ``plot``; return the exit code (0 done, 1 error, 2 usage, 130 Ctrl-C)."""
    tool_args, ros_args = split_ros_args(args)
    parsed = build_parser().parse_args(tool_args)
    try:
        with signals_raise():
            return run(parsed, ros_args)
    except KeyboardInterrupt:
        sys.stderr.write('plot: interrupted\n')
        return 130
    except (ToolError, FieldError) as err:
        sys.stderr.write(f'plot: error: {err}\n')
        return 1


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
