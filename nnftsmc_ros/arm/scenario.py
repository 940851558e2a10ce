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

**Robot** (issue 22; doc/robots.md): ``robot:`` absent (or ``{name: paper_arm}``) is the paper's
arm above, bit for bit.  ``robot: {name: ur5}`` / ``{name: panda}`` (example-robot-data, panda
with its 7 arm joints) or ``{urdf: path}`` (relative to the scenario's folder, then the working
directory, then the shipped ``config/robots/``) is a URDF arm of n joints: the position,
velocity and reference lists have n entries, and ``plant:`` takes (every per-joint value one
number or a list of n)::

    plant: {payload_mass: 1.0, payload_com: [0, 0, 0.05], payload_inertia: [0.001, 0.001, 0.001],
            inertia_error: 0.0,        # true links (1 + e) x the URDF's (one or n numbers)
            viscous: 0.5, friction: 1.0,   # N m s/rad, N m; absent: the URDF's <dynamics>
            disturbance_amplitude: 1.0,    # d of d sin(dq), N m
            torque_limit: [...]}           # absent: the URDF's effort limits; null: none
    model_error: 0.0           # nominal links (1 + model_error) x the URDF's (no payload)

:func:`.robot_plant.plant_and_model` builds (true plant, nominal model) from either kind.
"""

from dataclasses import dataclass
import difflib
import os

import yaml

from .dynamics import ArmParameters
from .joint_trajectory import (JointLimits, parse_points, trajectory_reference,
                               TrajectoryRefused, validate)
from .limits import (DEFAULT_TORQUE_LIMIT, MAX_POSITION, MAX_TORQUE, MAX_VELOCITY,
                     parse_torque_limit)
from .robot_model import checked_number, RobotModelError
from .trajectory import JointReference, MultiSineReference, Sine
from ..names import JOINT_NAMES
from ..package_files import find_shipped_file, shipped_file_candidates
from ..param_values import cut, short_repr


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
          'friction': 1e4, 'disturbance_amplitude': 1e4, 'model_error': 1e3,
          'payload_mass': 1e4, 'payload_com': 1e2, 'payload_inertia': 1e4, 'viscous': 1e4,
          'inertia_error': 1e3}
#: Keys of a URDF arm's ``plant:``.
ROBOT_PLANT_KEYS = ('payload_mass', 'payload_com', 'payload_inertia', 'inertia_error',
                    'viscous', 'friction', 'disturbance_amplitude', 'torque_limit')


@dataclass(frozen=True)
class RobotSpec:
    """A scenario's URDF robot: example-robot-data ``name`` or ``urdf`` path, n, joint names."""

    name: str
    urdf: str
    n: int
    joint_names: tuple

    @property
    def source(self):
        """Return what :meth:`.urdf_model.UrdfModel.load` takes: the name or the path."""
        return self.urdf if self.urdf is not None else self.name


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
    robot: RobotSpec = None
    robot_plant: object = None

    @property
    def n(self):
        """Return the number of joints."""
        return len(self.position)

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
    return short_repr(value, limit)


_cut = cut  # text on one line, cut to a limit


def _number(value, field, positive=False, minimum=None, bound=None):
    value = checked_number(value, field, positive, minimum, ScenarioError, _short)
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
    """Return ``data[key]``; else ScenarioError, naming a near key (a typo) if there is one."""
    if key not in data:
        near = difflib.get_close_matches(key, [k for k in data if isinstance(k, str)], 1, 0.75)
        hint = (f' (unknown key {_short(near[0], 60)}: did you mean {key!r}?)' if near
                else '')
        raise ScenarioError(f'{field}{key}: missing{hint}')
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


def _sines(ref, joint_names):
    """Return the multi-sine reference of a ``reference:`` list (one entry per joint)."""
    n = len(joint_names)
    if not isinstance(ref, list) or len(ref) != n:
        joints = f' (joints {", ".join(joint_names)})' if n != 2 else ''
        raise ScenarioError(f'reference: expected a list of {n} joint references{joints}, '
                            f'got {_short(ref)}')
    return MultiSineReference((_joint_reference(r, f'reference[{j}]')
                               for j, r in enumerate(ref)), n)


def _trajectory(data, position, velocity, joints, limits):
    """Return the reference of a ``trajectory:`` (JTC-style points from the initial state)."""
    try:
        names, rows = parse_points(data, tuple(joints))
        goal = validate(tuple(joints), names, rows, limits)
    except TrajectoryRefused as exc:
        raise ScenarioError(f'trajectory: {exc.text}') from None
    except ValueError as exc:
        raise ScenarioError(_cut(exc, 200)) from None
    zero = (0.0,) * len(position)
    return trajectory_reference(goal, (position, velocity, zero))


def _reference(data, position, velocity, joints, limits):
    """Return the scenario's reference: the ``reference:`` sines or a ``trajectory:``."""
    if 'trajectory' in data:
        if 'reference' in data:
            raise ScenarioError('trajectory: give either reference or trajectory, not both')
        return _trajectory(data['trajectory'], position, velocity, joints, limits)
    return _sines(_required(data, 'reference', ''), joints)


def _numbers(value, field, n):
    """Return a list of exactly n numbers as a tuple (``field`` names it in errors)."""
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ScenarioError(f'{field}: expected a list of {n} numbers (one per joint), got '
                            f'{_short(value)}')
    return tuple(_number(v, f'{field}[{i}]') for i, v in enumerate(value))


def _one_or_n(value, field, n, minimum=None):
    """Return one number (float) or a list of n numbers (tuple), checked."""
    if isinstance(value, (list, tuple)):
        out = _numbers(value, field, n)
        if minimum is not None and any(v < minimum for v in out):
            raise ScenarioError(f'{field}: every entry must be >= {minimum}, got {list(out)}')
        return out
    return _number(value, field, minimum=minimum)


def _urdf_path(path, base_dir):
    """Resolve a scenario's URDF path: absolute, the scenario's folder, cwd, shipped files."""
    if not isinstance(path, str) or not path:
        raise ScenarioError(f'robot.urdf: expected a path, got {_short(path)}')
    if os.path.isabs(path):
        return path
    candidates = ([os.path.join(base_dir, path)] if base_dir else []) + [os.path.abspath(path)]
    shipped = find_shipped_file(*path.split('/')) or find_shipped_file(
        'config', 'robots', *path.split('/'))
    candidates += [shipped] if shipped else []
    return next((c for c in candidates if os.path.isfile(c)), candidates[0])


def _robot_spec(data, base_dir):
    """Return the scenario's RobotSpec (loads the URDF to know n), or None: the paper's arm."""
    robot = data.get('robot')
    if robot is None:
        return None
    robot = _mapping(robot, 'robot')
    unknown = set(robot) - {'name', 'urdf'}
    if unknown:
        raise ScenarioError(f'robot: unknown keys {_keys(unknown)}')
    if ('name' in robot) == ('urdf' in robot):
        raise ScenarioError('robot: give exactly one of name (paper_arm, ur5, panda, kinova) and '
                            'urdf')
    if robot.get('name') == 'paper_arm':
        return None
    from .urdf_model import UrdfModel
    urdf = _urdf_path(robot['urdf'], base_dir) if 'urdf' in robot else None
    name = robot.get('name')
    if name is not None and not isinstance(name, str):
        raise ScenarioError(f'robot.name: expected a string, got {_short(name)}')
    try:
        model = UrdfModel.load(urdf if urdf is not None else name)
    except RobotModelError as exc:
        raise ScenarioError(f'robot: {_cut(exc, 300)}') from None
    return RobotSpec(model.name, urdf, model.n, model.joint_names), model


def _robot_scenario(data, name, duration, dt, spec, model):
    """Validate the n-joint part of a URDF arm's scenario and return its :class:`Scenario`."""
    from .robot_plant import RobotPlantParameters
    n = spec.n
    init = _mapping(_required(data, 'initial_state', ''), 'initial_state')
    position = _numbers(_required(init, 'position', 'initial_state.'),
                        'initial_state.position', n)
    velocity = _numbers(_required(init, 'velocity', 'initial_state.'),
                        'initial_state.velocity', n)
    for j, jn in enumerate(spec.joint_names):
        lo, hi = model.position_lower[j], model.position_upper[j]
        if not lo <= position[j] <= hi:
            raise ScenarioError(f'initial_state.position[{j}]: {position[j]} rad is outside '
                                f"{jn}'s limits [{lo:g}, {hi:g}] (URDF)")
        if abs(velocity[j]) > model.velocity_limit[j]:
            raise ScenarioError(f'initial_state.velocity[{j}]: {velocity[j]} rad/s is beyond '
                                f"{jn}'s velocity limit {model.velocity_limit[j]:g} (URDF)")
    limits = JointLimits(tuple(float(v) for v in model.position_lower),
                         tuple(float(v) for v in model.position_upper),
                         tuple(float(v) for v in model.velocity_limit))
    reference = _reference(data, position, velocity, spec.joint_names, limits)
    plant = _mapping(data.get('plant', {}), 'plant')
    unknown = set(plant) - set(ROBOT_PLANT_KEYS)
    if unknown:
        raise ScenarioError(f'plant: unknown keys {_keys(unknown)} (a URDF arm takes '
                            f'{", ".join(ROBOT_PLANT_KEYS)})')
    com = _numbers(plant.get('payload_com', [0.0, 0.0, 0.0]), 'plant.payload_com', 3)
    inertia = _numbers(plant.get('payload_inertia', [0.0, 0.0, 0.0]), 'plant.payload_inertia',
                       3)
    if min(inertia) < 0.0:
        raise ScenarioError(f'plant.payload_inertia: must be >= 0, got {list(inertia)}')
    inertia_error = _one_or_n(plant.get('inertia_error', 0.0), 'plant.inertia_error', n)
    model_error = _one_or_n(data.get('model_error', 0.0), 'model_error', n)
    for field, err in (('plant.inertia_error', inertia_error), ('model_error', model_error)):
        if min(err if isinstance(err, tuple) else (err,)) <= -1.0:
            raise ScenarioError(f'{field}: must be > -1, got {err}')
    friction = {k: None if plant.get(k) is None
                else _one_or_n(plant[k], f'plant.{k}', n, minimum=0.0)
                for k in ('viscous', 'friction')}
    params = RobotPlantParameters(
        payload_mass=_number(plant.get('payload_mass', 0.0), 'plant.payload_mass',
                             minimum=0.0),
        payload_com=com, payload_inertia=inertia, inertia_error=inertia_error,
        viscous=friction['viscous'], friction=friction['friction'],
        disturbance_amplitude=_one_or_n(plant.get('disturbance_amplitude', 0.0),
                                        'plant.disturbance_amplitude', n))
    if 'torque_limit' not in plant:
        limit = tuple(float(v) for v in model.effort_limit)
    elif plant['torque_limit'] is None:
        limit = None
    else:
        limit = _one_or_n(plant['torque_limit'], 'plant.torque_limit', n)
        limit = limit if isinstance(limit, tuple) else (limit,) * n
        if not all(0.0 < v <= MAX_TORQUE for v in limit):
            raise ScenarioError(f'plant.torque_limit: every entry must be > 0 and <= '
                                f'{MAX_TORQUE:g} N m, got {list(limit)}')
    return Scenario(name, duration, dt, position, velocity, reference, None, model_error,
                    limit, spec, params)


def scenario_from_dict(data, base_dir=None):
    """
    Validate a scenario dictionary (the YAML's content) and return a :class:`Scenario`.

    ``base_dir``: the scenario file's folder, for a relative ``robot.urdf`` path.
    """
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
    robot = _robot_spec(data, base_dir)
    if robot is not None:
        return _robot_scenario(data, name, duration, dt, *robot)
    init = _mapping(_required(data, 'initial_state', ''), 'initial_state')
    position = _pair(_required(init, 'position', 'initial_state.'), 'initial_state.position')
    velocity = _pair(_required(init, 'velocity', 'initial_state.'), 'initial_state.velocity')
    reference = _reference(data, position, velocity, JOINT_NAMES,
                           JointLimits.uniform(len(JOINT_NAMES), MAX_POSITION, MAX_VELOCITY))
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


def scenario_from_text(text, source='scenario', base_dir=None):
    """
    Parse and validate a scenario from YAML ``text`` (str or bytes); ``source`` names it.

    ``base_dir``: the folder a relative ``robot.urdf`` path is taken from first.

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
        return scenario_from_dict(data, base_dir)
    except ScenarioError as exc:
        raise ScenarioError(f'{source}: {exc}') from None
    except RecursionError:
        raise ScenarioError(f'{source}: nested too deeply') from None


def resolve_scenario_path(path):
    """
    Return ``path`` if it is a file, else the shipped scenario of that name, else ``path``.

    A shipped scenario is named by its file name (``panda_default.yaml``) or its stem
    (``panda_default``), from any working directory: ``config/scenarios/`` of the source
    tree or of the installed share/.
    """
    if os.path.isfile(path) or os.sep in str(path):
        return path
    name = str(path) if str(path).endswith('.yaml') else f'{path}.yaml'
    return find_shipped_file('config', 'scenarios', name) or path


def load_scenario(path=None):
    """
    Read and validate a scenario YAML file (default: ``paper_default.yaml``).

    ``path`` may name a shipped scenario (:func:`resolve_scenario_path`).
    """
    path = resolve_scenario_path(path) if path else default_scenario_path()
    try:
        with open(path, 'rb') as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError, TypeError) as exc:
        raise ScenarioError(f'cannot read scenario file {path}: {exc}') from None
    return scenario_from_text(raw, str(path), os.path.dirname(os.path.abspath(path)))
