"""
Scenario files: the YAML interface every runner takes (benchmark, nodes, training, demo).

Schema (``config/scenarios/paper_default.yaml`` is the default)::

    name: paper_default
    duration: 10.0            # s
    dt: 0.001                 # s, integration and control period
    initial_state: {position: [0.0, 0.0], velocity: [0.0, 0.0]}   # rad, rad/s
    reference:                # per joint: q_d = offset + sum amplitude sin(frequency t + phase)
      - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
      - {offset: 0.0, sines: [{amplitude: 1.0, frequency: 1.0, phase: 0.0}]}
    plant: {payload_scale: 1.0, friction: 2.0, disturbance_amplitude: 10.0}
    model_error: 0.0          # nominal rho^ = (1 + model_error) rho

Optional extra fields: ``plant.torque_limit`` (N m, null for none), ``description``.
A malformed file raises :class:`ScenarioError` naming the field.
"""

from dataclasses import dataclass
import math
import os

import yaml

from .dynamics import ArmParameters
from .trajectory import JointReference, MultiSineReference, Sine


class ScenarioError(ValueError):
    """A scenario file or dictionary that does not follow the schema."""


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
    torque_limit: float = None

    @property
    def steps(self):
        """Return the number of control ticks, duration / dt (rounded)."""
        return int(round(self.duration / self.dt))


def default_scenario_path():
    """Return the path of ``paper_default.yaml`` (source tree or installed share/)."""
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join(here, '..', '..', 'config', 'scenarios', 'paper_default.yaml')]
    # Installed layout: <prefix>/lib/python3.X/site-packages/nnftsmc_ros/arm -> <prefix>/share
    prefix = os.path.abspath(os.path.join(here, '..', '..', '..', '..', '..'))
    candidates.append(os.path.join(prefix, 'share', 'nnftsmc_ros', 'config', 'scenarios',
                                   'paper_default.yaml'))
    for path in candidates:
        if os.path.isfile(path):
            return os.path.abspath(path)
    raise ScenarioError('paper_default.yaml not found in ' + ', '.join(candidates))


def _number(value, field, positive=False, minimum=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{field}: expected a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ScenarioError(f'{field}: must be finite, got {value!r}')
    if positive and value <= 0.0:
        raise ScenarioError(f'{field}: must be > 0, got {value!r}')
    if minimum is not None and value < minimum:
        raise ScenarioError(f'{field}: must be >= {minimum}, got {value!r}')
    return value


def _pair(value, field):
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f'{field}: expected a list of 2 numbers, got {value!r}')
    return tuple(_number(v, f'{field}[{i}]') for i, v in enumerate(value))


def _mapping(value, field):
    if not isinstance(value, dict):
        raise ScenarioError(f'{field}: expected a mapping, got {value!r}')
    return value


def _required(data, key, field):
    if key not in data:
        raise ScenarioError(f'{field}{key}: missing')
    return data[key]


def _joint_reference(data, field):
    data = _mapping(data, field)
    offset = _number(data.get('offset', 0.0), field + '.offset')
    sines = data.get('sines', [])
    if not isinstance(sines, list):
        raise ScenarioError(f'{field}.sines: expected a list, got {sines!r}')
    terms = []
    for k, term in enumerate(sines):
        tf = f'{field}.sines[{k}]'
        term = _mapping(term, tf)
        unknown = set(term) - {'amplitude', 'frequency', 'phase'}
        if unknown:
            raise ScenarioError(f'{tf}: unknown keys {sorted(unknown)}')
        terms.append(Sine(_number(_required(term, 'amplitude', tf + '.'), tf + '.amplitude'),
                          _number(_required(term, 'frequency', tf + '.'), tf + '.frequency'),
                          _number(term.get('phase', 0.0), tf + '.phase')))
    return JointReference(offset, tuple(terms))


def scenario_from_dict(data):
    """Validate a scenario dictionary (the YAML's content) and return a :class:`Scenario`."""
    data = _mapping(data, 'scenario')
    name = _required(data, 'name', '')
    if not isinstance(name, str) or not name:
        raise ScenarioError(f'name: expected a non-empty string, got {name!r}')
    duration = _number(_required(data, 'duration', ''), 'duration', positive=True)
    dt = _number(_required(data, 'dt', ''), 'dt', positive=True)
    if dt > duration:
        raise ScenarioError(f'dt: {dt} is longer than duration {duration}')
    init = _mapping(_required(data, 'initial_state', ''), 'initial_state')
    position = _pair(_required(init, 'position', 'initial_state.'), 'initial_state.position')
    velocity = _pair(_required(init, 'velocity', 'initial_state.'), 'initial_state.velocity')
    ref = _required(data, 'reference', '')
    if not isinstance(ref, list) or len(ref) != 2:
        raise ScenarioError(f'reference: expected a list of 2 joint references, got {ref!r}')
    reference = MultiSineReference(_joint_reference(r, f'reference[{j}]')
                                   for j, r in enumerate(ref))
    plant = _mapping(_required(data, 'plant', ''), 'plant')
    unknown = set(plant) - {'payload_scale', 'friction', 'disturbance_amplitude', 'torque_limit'}
    if unknown:
        raise ScenarioError(f'plant: unknown keys {sorted(unknown)}')
    params = ArmParameters(
        payload_scale=_number(plant.get('payload_scale', 1.0), 'plant.payload_scale',
                              positive=True),
        friction=_number(plant.get('friction', 2.0), 'plant.friction', minimum=0.0),
        disturbance_amplitude=_number(plant.get('disturbance_amplitude', 10.0),
                                      'plant.disturbance_amplitude'))
    limit = plant.get('torque_limit')
    if limit is not None:
        limit = _number(limit, 'plant.torque_limit', positive=True)
    model_error = _number(data.get('model_error', 0.0), 'model_error')
    if model_error <= -1.0:
        raise ScenarioError(f'model_error: must be > -1, got {model_error}')
    return Scenario(name, duration, dt, position, velocity, reference, params,
                    model_error, limit)


def load_scenario(path=None):
    """Read and validate a scenario YAML file (default: ``paper_default.yaml``)."""
    path = path or default_scenario_path()
    try:
        with open(path, 'r', encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise ScenarioError(f'cannot read scenario file {path}: {exc}') from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f'scenario file {path} is not valid YAML: {exc}') from exc
    try:
        return scenario_from_dict(data)
    except ScenarioError as exc:
        raise ScenarioError(f'{path}: {exc}') from exc
