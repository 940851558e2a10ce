"""
arm_sim's parameters as a schema: defaults, types, ranges, one clear line per refusal (no rclpy).

Every value, given at start (``--ros-args -p``, a params file, overrides) or set at run time
(``ros2 param set``, only the parameters marked ``runtime``), goes through
:meth:`ParamSpec.validate`: a number that is NaN, infinite, of the wrong type or out of its
range, a list of the wrong length, an unknown choice raise :class:`ParameterError` with the
parameter's name and the reason, e.g. ``watchdog_timeout: must be > 0 s, got nan``.  The node
declares every parameter with dynamic typing and leaves the checks to this schema, so
``torque_limit:=abc`` is refused with the reason instead of rclpy's type exception.
"""

from dataclasses import dataclass
import math

from .limits import MAX_TORQUE, parse_torque_limit
from ..names import EXECUTORS, MODES
from ..param_values import check_regular_file, short_repr


class ParameterError(ValueError):
    """A parameter value that the schema refuses; the message names the parameter."""


def _short(value):
    return short_repr(value, 60)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _as_list(value):
    """Return a list from a parameter array value (list, tuple, array.array) or None."""
    if isinstance(value, (str, bytes)) or value is None:
        return None
    try:
        return list(value)
    except TypeError:
        return None


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: name, default, kind, bounds, description; ``runtime``: settable while running.

    Kinds: ``float`` and ``int`` (``low`` <= v <= ``high``; ``low_open``: v > ``low``), ``bool``,
    ``str``, ``choice`` (one of ``choices``), ``floats`` (a list of ``length`` finite numbers,
    each |v| <= ``high``), ``ints`` (a list of integers >= 0), ``strings`` (a list of strings),
    ``torque_limit`` (0 or an empty list: the scenario's; else a number or a list, each in
    (0, MAX_TORQUE] N m).  The joint count is the scenario's, known only once it is loaded:
    :class:`~.sim_loop.ArmSimCore` checks that a list has one entry per joint.
    """

    name: str
    default: object
    kind: str
    description: str
    low: float = None
    high: float = None
    low_open: bool = False
    unit: str = ''
    choices: tuple = ()
    length: int = None
    runtime: bool = False
    #: ``str`` only: a file path, refused unless empty, not there yet or a regular file.
    file: bool = False

    def _range_text(self):
        unit = f' {self.unit}' if self.unit else ''
        low = f'> {self.low:g}' if self.low_open else f'>= {self.low:g}'
        if self.low is not None and self.high is not None:
            return f'must be {low} and <= {self.high:g}{unit}'
        if self.low is not None:
            return f'must be {low}{unit}'
        return f'must be <= {self.high:g}{unit}'

    def _number(self, value, integer=False):
        if integer:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f'{self.name}: expected an integer, got {_short(value)}')
        elif not _is_number(value):
            raise ParameterError(f'{self.name}: expected a number, got {_short(value)}')
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(f'{self.name}: must be finite, got {value!r}')
        too_low = self.low is not None and (value <= self.low if self.low_open
                                            else value < self.low)
        too_high = self.high is not None and value > self.high
        if too_low or too_high:
            raise ParameterError(f'{self.name}: {self._range_text()}, got {value!r}')
        return value

    def validate(self, value):
        """Return the value, normalised (floats as float, lists as tuples); else raise."""
        kind = self.kind
        if kind == 'float':
            return self._number(value)
        if kind == 'int':
            return self._number(value, integer=True)
        if kind == 'bool':
            if not isinstance(value, bool):
                raise ParameterError(f'{self.name}: expected true or false, got {_short(value)}')
            return value
        if kind == 'str':
            if not isinstance(value, str):
                raise ParameterError(f'{self.name}: expected a string, got {_short(value)}')
            if self.file:
                try:
                    check_regular_file(self.name, value)
                except ValueError as exc:
                    raise ParameterError(str(exc)) from None
            return value
        if kind == 'choice':
            if value not in self.choices:
                raise ParameterError(f'{self.name}: must be one of {", ".join(self.choices)}, '
                                     f'got {_short(value)}')
            return value
        if kind == 'torque_limit':
            return self._torque_limit(value)
        items = _as_list(value)
        if items is None:
            raise ParameterError(f'{self.name}: expected a list, got {_short(value)}')
        if kind == 'floats':
            if self.length is not None and len(items) != self.length:
                raise ParameterError(f'{self.name}: expected {self.length} numbers, got '
                                     f'{_short(value)}')
            out = []
            for i, v in enumerate(items):
                if not _is_number(v) or not math.isfinite(float(v)):
                    raise ParameterError(f'{self.name}[{i}]: expected a finite number, got '
                                         f'{_short(v)}')
                if self.high is not None and abs(float(v)) > self.high:
                    raise ParameterError(f'{self.name}[{i}]: magnitude must be <= '
                                         f'{self.high:g} {self.unit}, got {float(v)!r}')
                out.append(float(v))
            return tuple(out)
        if kind == 'ints':
            out = []
            for i, v in enumerate(items):
                if isinstance(v, str) and v.strip().isdigit():
                    v = int(v)
                if isinstance(v, str) and not v.strip():
                    continue
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise ParameterError(f'{self.name}[{i}]: expected an integer >= 0, got '
                                         f'{_short(v)}')
                out.append(v)
            return tuple(out)
        if kind == 'strings':
            if any(not isinstance(v, str) for v in items):
                raise ParameterError(f'{self.name}: expected a list of strings, got '
                                     f'{_short(value)}')
            return tuple(items)
        raise ParameterError(f'{self.name}: unknown kind {kind!r}')  # a schema bug

    def _torque_limit(self, value):
        items = _as_list(value)
        if items is not None and not items:
            return None
        if _is_number(value) and value == 0:
            return None
        try:
            return parse_torque_limit(items if items is not None else value, self.name, n=None)
        except ValueError as exc:
            raise ParameterError(f'{exc} (0 or []: the scenario limit)') from None


def _p(name, default, kind, description, **kw):
    return ParamSpec(name, default, kind, description, **kw)


#: The arm_sim node's parameters (README "arm_sim parameters" and doc/ros_graph.md).
ARM_SIM_PARAMETERS = (
    _p('scenario_file', '', 'str', 'scenario YAML; empty: the packaged paper_default',
       file=True),
    _p('mode', 'lockstep', 'choice', 'lockstep | realtime', choices=MODES),
    _p('torque_limit', 0.0, 'torque_limit',
       'clamp |tau_j| to this, N m: a number (every joint) or one per joint, in the order of '
       '/joint_states; 0 or []: the plant.torque_limit of the scenario (the paper arm: '
       '[400, 200]; a URDF arm: its effort limits)', runtime=True),
    _p('command_timeout', 1.0, 'float',
       'lockstep: republish the state when no command came for this long, s (0, 3600]',
       low=0.0, low_open=True, high=3600.0, unit='s', runtime=True),
    _p('watchdog_timeout', 0.05, 'float',
       'realtime: apply watchdog_torque when no valid command came for this long, s (0, 60]',
       low=0.0, low_open=True, high=60.0, unit='s', runtime=True),
    _p('watchdog_torque', [0.0, 0.0], 'floats',
       'the safe torque, N m, one per joint (realtime watchdog and faults; clamped by the '
       'torque limit); [] or all zero: 0 on every joint', high=MAX_TORQUE, unit='N m',
       runtime=True),
    _p('realtime_loop', 'thread', 'choice',
       'realtime: thread (a loop sleeping to each period) | timer (an rclpy timer)',
       choices=('thread', 'timer')),
    _p('realtime_spin', 0.0, 'float',
       'realtime thread: busy-wait the last this many s before each period instead of '
       'sleeping (the sleep wakes up late by 50-100 us or more); 0: sleep only; [0, 0.1]',
       low=0.0, high=0.1, unit='s'),
    _p('realtime_priority', 0, 'int',
       'SCHED_FIFO priority 1-99 of all threads (needs CAP_SYS_NICE / root; falls back to '
       'nice -10, then nothing, with a warning); 0: normal scheduling', low=0, high=99),
    _p('cpu_affinity', [], 'ints',
       'CPUs this process may run on (os.sched_setaffinity), e.g. [0]; empty: all'),
    _p('gc_disable', False, 'bool',
       'turn the garbage collector off while running (a young-generation collection every '
       'second from the housekeeping timer instead)'),
    _p('max_catch_up', 10, 'int',
       'realtime: most missed periods stepped at once after a late wake-up, [1, 100000]',
       low=1, high=100000, runtime=True),
    _p('wait_for_controller', True, 'bool',
       'start only once /joint_states has a subscriber and the commands a publisher'),
    _p('start_requires_subscribers', [], 'strings',
       'start gate: also wait for these subscriptions, entries TOPIC:N (at least N '
       'subscriptions, e.g. /joint_states:2) or TOPIC@NODE (a subscription of node NODE, '
       'e.g. /reference@recorder); empty: no gate'),
    _p('start_gate_settle', 0.25, 'float',
       'start gate: once met, wait this long more (s) so that the publishers of the other '
       'nodes match the new subscriptions too; [0, 60]', low=0.0, high=60.0, unit='s'),
    _p('start_gate_timeout', 0.0, 'float',
       'start gate: start anyway (with a warning) after this long, s; 0: wait forever',
       low=0.0, high=1e6, unit='s'),
    _p('qos_depth', 1, 'int', 'history depth of /joint_states and the commands, [1, 100000]',
       low=1, high=100000),
    _p('publisher_depth', 0, 'int',
       'history depth of the publishers of /joint_states and /clock (a slow reader such as a '
       'recorder loses what falls out of it); 0: qos_depth', low=0, high=1000000),
    _p('record_file', '', 'str', 'write the run (npz) here when it ends; empty: do not record',
       file=True),
    _p('exit_on_done', False, 'bool', 'stop the node once the run has ended'),
    _p('warn_period', 1.0, 'float',
       'minimum time between two warnings of a kind, s [0, 3600]', low=0.0, high=3600.0,
       unit='s', runtime=True),
    _p('diagnostics_period', 1.0, 'float',
       'period of the arm_sim status on /diagnostics, s [0.05, 60]', low=0.05, high=60.0,
       unit='s'),
    _p('executor', 'events', 'choice', 'events | single', choices=EXECUTORS),
    _p('reuse_messages', True, 'bool',
       'fill one preallocated message per topic (false: a new message per tick)'),
)

SPECS = {spec.name: spec for spec in ARM_SIM_PARAMETERS}


def validate_parameters(values, specs=SPECS):
    """
    Return ``{name: validated value}`` for ``values`` (a mapping of the parameters' values).

    Raises :class:`ParameterError` for the first value refused (the message names it).
    Names that the schema does not know are passed through unchanged.
    """
    out = {}
    for name, value in values.items():
        spec = specs.get(name)
        out[name] = spec.validate(value) if spec is not None else value
    return out


def validate_runtime_change(name, value, specs=SPECS):
    """
    Return the validated value of a run-time ``ros2 param set`` of ``name``; else raise.

    Only parameters marked ``runtime`` may change while running; the others are refused
    with a reason that says so.  Names the schema does not know (``use_sim_time``) pass.
    """
    spec = specs.get(name)
    if spec is None:
        return value
    if not spec.runtime:
        raise ParameterError(f'{name}: cannot change while running (restart the node); '
                             f'run-time parameters: '
                             f'{", ".join(s.name for s in specs.values() if s.runtime)}')
    return spec.validate(value)
