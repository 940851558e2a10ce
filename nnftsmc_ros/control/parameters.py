"""
The controller node's parameters: schema, and validation at start and at run time (no rclpy).

:data:`PARAMETERS` lists every parameter but the gains (name -> :class:`Param`); the gains are
``<law>.<gain>`` for every entry of :data:`nnftsmc_ros.control.controllers.DEFAULT_GAINS`,
validated by :func:`nnftsmc_ros.control.controllers.validate_gains` (admissible ranges and
the measured stability bounds).  :func:`check_value` refuses a wrong type, NaN / Inf and a
value outside the parameter's range with one line; :func:`plan_changes` validates a set of
run-time changes as a whole (one bad value refuses them all) and returns what to apply.
"""

from dataclasses import dataclass, field
import math

from .controllers import DEFAULT_GAINS, LAW_NAMES, validate_gains
from .saturation import SATURATION_MODES
from ..names import CONTROLLER_MODES, DONE_NAME, EXECUTORS
from ..param_values import check_regular_file, short_repr


@dataclass(frozen=True)
class Param:
    """One parameter: default (its type is the parameter's), meaning, limits."""

    default: object
    text: str
    runtime: bool = False
    low: float = None
    high: float = None
    choices: tuple = ()
    dynamic: bool = False
    #: A value other than 0 must be at least this (e.g. a timer period).
    floor: float = None
    #: A list of distinct non-empty names (dynamic typing: the default is empty).
    names: bool = False
    #: A file path (to read or to write): '', a path not there yet, or a regular file.
    file: bool = False


#: Every parameter of the controller but the gains, in declaration order.
PARAMETERS = {
    'scenario_file': Param('', 'scenario YAML (reference, dt, nominal model); empty: '
                           'paper_default', file=True),
    'control_law': Param('nnftsmc', ' | '.join(LAW_NAMES), True, choices=LAW_NAMES),
    'checkpoint': Param('', 'ddpg_nnftsmc compensator checkpoint (npz); empty: no '
                        'compensator, a = 0', True, file=True),
    'learn_online': Param(False, 'ddpg_nnftsmc: send transitions to the trainer and take its '
                          'weights (ros/live_link.py); needs a checkpoint'),
    'transitions_every': Param(100, 'learn_online: ticks per transition batch', low=0,
                               high=1_000_000),
    'exploration_sigma': Param(0.05, 'learn_online: exploration noise std (normalised '
                               'action, eq. 27)', low=0.0, high=1.0),
    'saturation': Param('', 'ddpg_nnftsmc / tde_nnftsmc: the torque sent when a joint would '
                        'pass its effort limit (URDF arms): clamp (per joint) | scale | '
                        "allocate (control/saturation.py); empty: the arm's default",
                        choices=('',) + SATURATION_MODES),
    'max_state_age': Param(0.0, 'reject states older than this by the node clock, s; 0: no '
                           'age check', True, low=0.0, high=3600.0),
    'fault_torque': Param(1e4, 'N m; a computed |tau| above this (or a non-finite one) '
                          'latches a fault: zero torque until ~/reset', True, low=1e-3,
                          high=1e9),
    'max_loop_delay': Param(2.0, 'periods; while the median delay of the commands arm_sim '
                            'applied (from the state effort, last 20 ticks) is at least this, '
                            'tde_nnftsmc / ddpg_nnftsmc hand over to NNFTSMC (its own gains) '
                            'until it is 0 again; 0: never', True, low=0.0, high=1e6),
    'publish_reference': Param(True, 'publish /reference', True),
    'publish_state': Param(True, 'publish ~/state diagnostics', True),
    'diagnostics_period': Param(1.0, 's between two /diagnostics messages (steady clock); '
                                '0: none', low=0.0, high=3600.0, floor=0.01),
    'qos_depth': Param(1, 'history depth of the loop topics', low=1, high=100_000),
    'publisher_depth': Param(0, 'history depth of the publishers (commands, /reference, '
                             '~/state; a slow reader such as a recorder loses what falls '
                             'out of it); 0: qos_depth', low=0, high=100_000),
    'done_topic': Param(DONE_NAME, 'latched end-of-run flag to follow (relative: inside the '
                        'namespace of the node)'),
    'record_file': Param('', 'write the episode (npz) here when the run ends',
                         file=True),
    'exit_on_done': Param(False, 'stop the node once the run has ended'),
    'warn_period': Param(1.0, 'minimum time between two warnings of a kind, s', True,
                         low=0.0, high=3600.0),
    'executor': Param('events', ' | '.join(EXECUTORS), choices=EXECUTORS),
    'reuse_messages': Param(True, 'fill one preallocated message per topic (false: new '
                            'messages per tick)'),
    'realtime_priority': Param(0, 'SCHED_FIFO priority 1-99 of all threads (needs '
                               'CAP_SYS_NICE / root; falls back to nice -10, then nothing, '
                               'with a warning); 0: normal scheduling', low=0, high=99),
    'cpu_affinity': Param([], 'CPUs this process may run on (os.sched_setaffinity), e.g. '
                          '[1]; empty: all', dynamic=True),
    'gc_disable': Param(False, 'turn the garbage collector off while running (a '
                        'young-generation collection every second instead)'),
    # Trajectories and a real driver (doc/trajectories.md, arm/joint_trajectory.py).
    'mode': Param('ticks', "ticks: arm_sim's states, stamped k dt (lockstep or realtime; "
                  "the scenario's run length and reference); driver: any driver's "
                  '/joint_states (any stamp, no run length, hold the first position until a '
                  'trajectory comes)',
                  choices=CONTROLLER_MODES),
    'hold_first_position': Param(False, 'ticks mode: until a trajectory comes, hold the '
                                 "position of the episode's first state instead of the "
                                 "scenario's reference (driver mode always does)"),
    'joint_names': Param([], "the driven joints in the order of the law's arrays; empty: "
                         "the model's (joint1, joint2)", dynamic=True, names=True),
    'allow_partial_joints_goal': Param(False, 'take trajectories naming only some joints '
                                       "(the others hold), as JTC's", True),
    'path_tolerance': Param(0.0, 'rad; |q - q_d| above it on any joint while a trajectory '
                            'runs aborts it and holds the position; 0: no check', True,
                            low=0.0, high=1e3),
    'trajectory_rate': Param(50.0, 'trajectories per second taken on average (bursts of 10); '
                             'more are refused and counted; 0: no limit', True, low=0.0,
                             high=1e6),
    'min_period': Param(0.25, 'driver: a state less than this many dt after the last one is '
                        'refused (rejected_period)', low=0.0, high=1e3),
    'max_period': Param(10.0, 'driver: a state more than this many dt after the last one is '
                        'refused unless the next follows it (rejected_jump, resynced)',
                        low=0.0, high=1e6),
    'controller_state_every': Param(10, 'ticks between two ~/controller_state messages '
                                    '(reference, feedback, error, output); 0: none', True,
                                    low=0, high=1_000_000),
}

#: Gains whose change rebuilds (and so resets) the law instead of editing it in place.
STRUCTURAL = {'rbf_smc': ('nodes', 'center_range', 'width')}


def gain_parameters():
    """Return [(``law.gain``, default)] for every law and gain of DEFAULT_GAINS."""
    return [(f'{law}.{key}', value) for law, gains in DEFAULT_GAINS.items()
            for key, value in gains.items()]


def declarations():
    """Return [(name, default, description, read_only, dynamic_typing)] of every parameter."""
    return ([(name, spec.default, spec.text, not spec.runtime, spec.dynamic)
             for name, spec in PARAMETERS.items()]
            + [(name, value, f'{name.split(".")[0]} gain (control/controllers.py, validated, '
                'bounded; a number or a list per joint)', False, True)
               for name, value in gain_parameters()])


def _type_name(value):
    return {bool: 'a bool', int: 'an integer', float: 'a float', str: 'a string'}.get(
        type(value), type(value).__name__)


def check_value(name, value):
    """
    Return ``value`` if it is valid for parameter ``name`` (not a gain), else raise ValueError.

    The type must be the default's (an integer is taken for a float and returned as float);
    numbers must be finite and inside [low, high]; strings with choices one of them;
    ``cpu_affinity`` a list of CPU numbers >= 0; a file parameter (``file``) empty or a
    regular file (a FIFO, a device or a directory is refused: reading one blocks).  Values
    in messages are cut (``param_values.short_repr``).
    """
    spec = PARAMETERS[name]
    default = spec.default
    if spec.names:
        names = list(value) if isinstance(value, (list, tuple)) else None
        if names is None or not all(isinstance(v, str) and v for v in names) \
                or len(set(names)) != len(names):
            raise ValueError(f'{name} must be a list of distinct names, got {value!r}')
        return names
    if spec.dynamic:
        values = list(value) if isinstance(value, (list, tuple)) else None
        if values is not None:  # strings of digits too (a params file may quote them)
            values = [int(v) if isinstance(v, str) and v.strip().isdigit() else v
                      for v in values]
        if values is None or not all(isinstance(v, int) and not isinstance(v, bool)
                                     and v >= 0 for v in values):
            raise ValueError(f'{name} must be a list of CPU numbers >= 0, got '
                             f'{short_repr(value)}')
        return values
    if isinstance(default, bool) or isinstance(default, str):
        if type(value) is not type(default):
            raise ValueError(f'{name} must be {_type_name(default)}, got {short_repr(value)}')
        if spec.choices and value not in spec.choices:
            raise ValueError(f'{name} {short_repr(value)} is not one of '
                             f'{", ".join(c or repr(c) for c in spec.choices)}')
        if spec.file:
            check_regular_file(name, value)
        return value
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or (isinstance(default, int) and not isinstance(value, int)):
        raise ValueError(f'{name} must be {_type_name(default)}, got {short_repr(value)}')
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if ((spec.low is not None and value < spec.low)
            or (spec.high is not None and value > spec.high)):
        raise ValueError(f'{name} must be in [{spec.low:g}, {spec.high:g}], got {value!r}')
    if spec.floor is not None and 0 < value < spec.floor:
        raise ValueError(f'{name} must be 0 or at least {spec.floor:g}, got {value!r}')
    return float(value) if isinstance(default, float) else int(value)


def check_start(values):
    """
    Validate the start-time values {name: value}; return (settings, gains) or raise ValueError.

    ``settings`` has every parameter of :data:`PARAMETERS`, ``gains`` {law: full gain dict}.
    """
    settings = {name: check_value(name, values[name]) for name in PARAMETERS}
    gains = {law: validate_gains(law, {key: values[f'{law}.{key}'] for key in defaults})
             for law, defaults in DEFAULT_GAINS.items()}
    return settings, gains


def check_given(values):
    """
    Check some start-time values {name: value} (e.g. a launcher's overrides); raise ValueError.

    Each parameter of :data:`PARAMETERS` through :func:`check_value`, the gains of each law
    together (:func:`validate_gains`: a bound may involve several gains); names of neither
    pass (the node has more, such as ``use_sim_time``).
    """
    gains = {}
    for name, value in values.items():
        law, _, key = name.partition('.')
        if name in PARAMETERS:
            check_value(name, value)
        elif key and law in DEFAULT_GAINS:
            gains.setdefault(law, {})[key] = value
    for law, given in gains.items():
        validate_gains(law, given)


@dataclass
class ChangePlan:
    """What a set of valid run-time changes does (see :func:`plan_changes`)."""

    law_name: str
    gains: dict
    rebuild: bool
    gains_changed: bool
    settings: dict = field(default_factory=dict)
    checkpoint: str = None


def plan_changes(running_law, gains, changes):
    """
    Validate run-time changes {name: value} against the running law and gains {law: dict}.

    Returns a :class:`ChangePlan` (``rebuild``: a new law object is needed - another law or
    an RBF structure change; ``gains_changed``: the running law's gains change in place;
    ``checkpoint``: a path to load, '' for none, None: unchanged), or raises ValueError with
    the reason.  Read-only parameters never get here (rclpy refuses them).
    """
    law_name, touched, settings, checkpoint = running_law, {}, {}, None
    for name, value in changes.items():
        if name == 'checkpoint':
            checkpoint = check_value(name, value)
        elif name == 'control_law':
            law_name = check_value(name, value)
        elif '.' in name and name.split('.', 1)[0] in DEFAULT_GAINS:
            law, key = name.split('.', 1)
            touched.setdefault(law, {})[key] = value
        elif name in PARAMETERS and PARAMETERS[name].runtime:
            settings[name] = check_value(name, value)
    new_gains = {law: validate_gains(law, dict(gains[law], **given))
                 for law, given in touched.items()}
    rebuild = law_name != running_law or any(
        key in touched.get(law_name, {}) for key in STRUCTURAL.get(law_name, ()))
    return ChangePlan(law_name, dict(gains, **new_gains), rebuild, law_name in new_gains,
                      settings, checkpoint)
