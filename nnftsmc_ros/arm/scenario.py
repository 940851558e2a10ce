"""
Scenario files: the YAML interface every runner takes (benchmark, nodes, training, demo).

Schema (``config/scenarios/paper_default.yaml`` is the default)::

    name: paper_default
    duration: 10.0            # s, (0, 3600]
    dt: 0.001                 # s, integration and control period, [1e-5, 0.1]
    initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}   # rad, rad/s
    reference:                # per joint: q_d = offset + sum amplitude sin(frequency t + phase)
      - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
      - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
    plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0,
            torque_limit: [400.0, 200.0]}
    model_error: 0.0          # nominal rho^ = (1 + model_error) rho

Instead of ``reference`` a scenario may carry JTC-style waypoints (:mod:`.joint_trajectory`;
doc/trajectories.md), followed from the initial state at t = 0 and held after the last one::

    trajectory:
      joint_names: [joint1, joint2]   # optional; default: the model's joints, in order
      points:                         # positions rad; velocities rad/s and accelerations
        - {positions: [0.5, -0.4], velocities: [0.0, 0.0], accelerations: [0.0, 0.0],
           time_from_start: 2.0}      # rad/s^2 optional (cubic / quintic), all points alike

``plant.torque_limit`` (N m) is a number (both joints) or a list [joint1, joint2]; when the key
is absent it is :data:`~.limits.DEFAULT_TORQUE_LIMIT` = [400, 200] (the compensator's design
bounds a_max, like ros2_control's effort limits); ``null`` means no limit (then only arm_sim's
fault bounds, :mod:`.limits`, stop a divergence).  ``description`` is optional.

Bounds (a value outside is refused naming the field): duration <= :data:`MAX_DURATION` s,
:data:`MIN_DT` <= dt <= :data:`MAX_DT` s, duration / dt <= :data:`MAX_STEPS` ticks (the records
of one run hold about 112 bytes per tick), at most :data:`MAX_SINES` sines per joint, every
number finite and within the magnitudes of :data:`BOUNDS`.  A malformed file (not YAML, not
UTF-8, not a mapping, larger than :data:`MAX_FILE_BYTES`) raises :class:`ScenarioError`, and
so does every field that does not follow the schema, e.g.
``reference[1].sines[0].amplitude: missing``; nothing else is raised.
"""

from dataclasses import dataclass
import math

import yaml

from .dynamics import ArmParameters
from .joint_trajectory import (JointLimits, parse_points, trajectory_reference,
                               TrajectoryRefused, validate)
from .limits import DEFAULT_TORQUE_LIMIT, MAX_POSITION, MAX_VELOCITY, parse_torque_limit
from .trajectory import JointReference, MultiSineReference, Sine
from ..names import JOINT_NAMES
from ..package_files import find_shipped_file, shipped_file_candidates


class ScenarioError(ValueError):
    """A scenario file or dictionary that does not follow the schema."""


#: s: the longest run a scenario may ask for.
MAX_DURATION = 3600.0
#: s: the shortest and longest tick period.
MIN_DT, MAX_DT = 1e-5, 0.1
#: Most ticks of one run, duration / dt (one hour at the paper's 1 ms).
MAX_STEPS = 3_600_000
#: Most sines in one joint's reference.
MAX_SINES = 100
#: Bytes: the largest scenario file read.
MAX_FILE_BYTES = 1_000_000
#: Largest magnitude of each field (beyond it the value is physically meaningless here).
BOUNDS = {'position': MAX_POSITION, 'velocity': MAX_VELOCITY, 'offset': 1e3,
          'amplitude': 1e3, 'frequency': 1e3, 'phase': 1e6, 'payload_scale': 1e3,
          'friction': 1e4, 'disturbance_amplitude': 1e4, 'model_error': 1e3}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario."""

    name: str
    duration: float
    dt: float
    position: tuple
    velocity: tuple
    reference: MultiSineReference
    params: ArmParameters
    model_error: float = 0.0
    torque_limit: tuple = DEFAULT_TORQUE_LIMIT

    @property
    def steps(self):
        """Return the number of control ticks, duration / dt (rounded)."""
        return int(round(self.duration / self.dt))


def default_scenario_path():
    """Return the path of ``paper_default.yaml`` (source tree or installed share/)."""
    parts = ('config', 'scenarios', 'paper_default.yaml')
    path = find_shipped_file(*parts)
    if path is None:
        raise ScenarioError('paper_default.yaml not found in '
                            + ', '.join(shipped_file_candidates(*parts)))
    return path


def _short(value, limit=80):
    """Return repr(value), cut to ``limit`` characters (error messages stay one line)."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # e.g. an int of more digits than repr allows
        text = f'<{type(value).__name__}>'
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _cut(text, limit):
    """Return ``text`` on one line, cut to ``limit`` characters."""
    text = ' '.join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _number(value, field, positive=False, minimum=None, bound=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{field}: expected a number, got {_short(value)}')
    try:
        value = float(value)
    except OverflowError:
        raise ScenarioError(f'{field}: must be finite, got a too large integer') from None
    if not math.isfinite(value):
        raise ScenarioError(f'{field}: must be finite, got {value!r}')
    if positive and value <= 0.0:
        raise ScenarioError(f'{field}: must be > 0, got {value!r}')
    if minimum is not None and value < minimum:
        raise ScenarioError(f'{field}: must be >= {minimum}, got {value!r}')
    if bound is None:
        bound = BOUNDS.get(field.rsplit('.', 1)[-1].split('[', 1)[0])
    if bound is not None and abs(value) > bound:
        raise ScenarioError(f'{field}: magnitude must be <= {bound:g}, got {value!r}')
    return value


def _pair(value, field):
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f'{field}: expected a list of 2 numbers, got {_short(value)}')
    return tuple(_number(v, f'{field}[{i}]') for i, v in enumerate(value))


def _mapping(value, field):
    if not isinstance(value, dict):
        raise ScenarioError(f'{field}: expected a mapping, got {_short(value)}')
    return value


def _keys(keys):
    """Return the keys sorted as text (YAML keys may be of mixed types)."""
    return _short(sorted(str(k) for k in keys), 200)


def _required(data, key, field):
    if key not in data:
        raise ScenarioError(f'{field}{key}: missing')
    return data[key]


def _joint_reference(data, field):
    data = _mapping(data, field)
    offset = _number(data.get('offset', 0.0), field + '.offset')
    sines = data.get('sines', [])
    if not isinstance(sines, list):
        raise ScenarioError(f'{field}.sines: expected a list, got {_short(sines)}')
    if len(sines) > MAX_SINES:
        raise ScenarioError(f'{field}.sines: at most {MAX_SINES} terms, got {len(sines)}')
    terms = []
    for k, term in enumerate(sines):
        tf = f'{field}.sines[{k}]'
        term = _mapping(term, tf)
        unknown = set(term) - {'amplitude', 'frequency', 'phase'}
        if unknown:
            raise ScenarioError(f'{tf}: unknown keys {_keys(unknown)}')
        terms.append(Sine(_number(_required(term, 'amplitude', tf + '.'), tf + '.amplitude'),
                          _number(_required(term, 'frequency', tf + '.'), tf + '.frequency'),
                          _number(term.get('phase', 0.0), tf + '.phase')))
    return JointReference(offset, tuple(terms))


def _sines(ref):
    if not isinstance(ref, list) or len(ref) != 2:
        raise ScenarioError('reference: expected a list of 2 joint references, got '
                            f'{_short(ref)}')
    return MultiSineReference(_joint_reference(r, f'reference[{j}]')
                              for j, r in enumerate(ref))


def _trajectory(data, position, velocity):
    """Return the reference of a ``trajectory:`` (JTC-style points from the initial state)."""
    joints = JOINT_NAMES[:len(position)]
    limits = JointLimits.uniform(len(joints), MAX_POSITION, MAX_VELOCITY)
    try:
        names, rows = parse_points(data, joints)
        goal = validate(joints, names, rows, limits)
    except TrajectoryRefused as exc:
        raise ScenarioError(f'trajectory: {exc.text}') from None
    except ValueError as exc:
        raise ScenarioError(_cut(exc, 200)) from None
    zero = (0.0,) * len(position)
    return trajectory_reference(goal, (position, velocity, zero))


def scenario_from_dict(data):
    """Validate a scenario dictionary (the YAML's content) and return a :class:`Scenario`."""
    data = _mapping(data, 'scenario')
    name = _required(data, 'name', '')
    if not isinstance(name, str) or not name:
        raise ScenarioError(f'name: expected a non-empty string, got {_short(name)}')
    duration = _number(_required(data, 'duration', ''), 'duration', positive=True,
                       bound=MAX_DURATION)
    dt = _number(_required(data, 'dt', ''), 'dt', positive=True, bound=MAX_DT)
    if dt < MIN_DT:
        raise ScenarioError(f'dt: must be >= {MIN_DT:g} s, got {dt!r}')
    if dt > duration:
        raise ScenarioError(f'dt: {dt} is longer than duration {duration}')
    if duration / dt > MAX_STEPS:
        raise ScenarioError(f'duration: {duration:g} s at dt {dt:g} s is '
                            f'{duration / dt:.0f} ticks, more than {MAX_STEPS}')
    init = _mapping(_required(data, 'initial_state', ''), 'initial_state')
    position = _pair(_required(init, 'position', 'initial_state.'), 'initial_state.position')
    velocity = _pair(_required(init, 'velocity', 'initial_state.'), 'initial_state.velocity')
    if 'trajectory' in data:
        if 'reference' in data:
            raise ScenarioError('trajectory: give either reference or trajectory, not both')
        reference = _trajectory(data['trajectory'], position, velocity)
    else:
        reference = _sines(_required(data, 'reference', ''))
    plant = _mapping(_required(data, 'plant', ''), 'plant')
    unknown = set(plant) - {'payload_scale', 'friction', 'disturbance_amplitude', 'torque_limit'}
    if unknown:
        raise ScenarioError(f'plant: unknown keys {_keys(unknown)}')
    params = ArmParameters(
        payload_scale=_number(plant.get('payload_scale', 1.0), 'plant.payload_scale',
                              positive=True),
        friction=_number(plant.get('friction', 2.0), 'plant.friction', minimum=0.0),
        disturbance_amplitude=_number(plant.get('disturbance_amplitude', 10.0),
                                      'plant.disturbance_amplitude'))
    try:
        limit = parse_torque_limit(plant.get('torque_limit', DEFAULT_TORQUE_LIMIT),
                                   'plant.torque_limit')
    except ValueError as exc:
        raise ScenarioError(_cut(exc, 200)) from None
    model_error = _number(data.get('model_error', 0.0), 'model_error')
    if model_error <= -1.0:
        raise ScenarioError(f'model_error: must be > -1, got {model_error}')
    return Scenario(name, duration, dt, position, velocity, reference, params,
                    model_error, limit)


def scenario_from_text(text, source='scenario'):
    """
    Parse and validate a scenario from YAML ``text`` (str or bytes); ``source`` names it.

    Raises only :class:`ScenarioError`: for bytes that are not UTF-8, text that is not YAML
    (or a YAML that Python cannot hold: a too deep nesting, an integer of too many digits),
    and every schema violation.
    """
    if isinstance(text, (bytes, bytearray)):
        if len(text) > MAX_FILE_BYTES:
            raise ScenarioError(f'{source}: larger than {MAX_FILE_BYTES} bytes')
        try:
            text = bytes(text).decode('utf-8')
        except UnicodeDecodeError as exc:
            raise ScenarioError(f'{source}: not UTF-8 text ({exc.reason} at byte '
                                f'{exc.start})') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{source}: not valid YAML: {_cut(exc, 300)}') from None
    except (ValueError, TypeError, OverflowError, RecursionError, MemoryError) as exc:
        raise ScenarioError(f'{source}: not a usable YAML file: {type(exc).__name__}: '
                            f'{_cut(exc, 200)}') from None
    try:
        return scenario_from_dict(data)
    except ScenarioError as exc:
        raise ScenarioError(f'{source}: {exc}') from None
    except RecursionError:
        raise ScenarioError(f'{source}: nested too deeply') from None


def load_scenario(path=None):
    """Read and validate a scenario YAML file (default: ``paper_default.yaml``)."""
    path = path or default_scenario_path()
    try:
        with open(path, 'rb') as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError, TypeError) as exc:
        raise ScenarioError(f'cannot read scenario file {path}: {exc}') from None
    return scenario_from_text(raw, str(path))
