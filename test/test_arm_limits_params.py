"""Unit tests: torque limits, fault bounds, arm_sim's parameter schema, start gate, scenarios."""

import math
import re

from nnftsmc_ros.arm.dynamics import BatchPlant, Plant
from nnftsmc_ros.arm.limits import (clamp_torque, DEFAULT_TORQUE_LIMIT, FaultLatch,
                                    parse_torque_limit, state_fault, torque_fault)
from nnftsmc_ros.arm.scenario import (default_scenario_path, load_scenario, MAX_STEPS,
                                      scenario_from_dict, scenario_from_text, ScenarioError)
from nnftsmc_ros.arm.sim_params import (ARM_SIM_PARAMETERS, ParameterError, SPECS,
                                        validate_parameters, validate_runtime_change)
from nnftsmc_ros.arm.start_gate import parse_start_gate, StartGate
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit


def test_torque_limit_parsing_and_clamp():
    """A number is both joints' limit, a list per joint; bad values are refused by name."""
    assert parse_torque_limit(50) == (50.0, 50.0)
    assert parse_torque_limit([400, 200.0]) == DEFAULT_TORQUE_LIMIT
    assert parse_torque_limit(None) is None
    for bad, text in ((0.0, 'must be > 0'), (-1.0, 'must be > 0'), (math.nan, 'finite'),
                      (1e6, '<= 100000'), ([1.0], 'list of 2'), ('abc', 'expected a number'),
                      ([1.0, True], 'x[1]: expected a number'), (10 ** 400, 'too large'),
                      ([1.0, -10 ** 400], 'x[1]: must be finite')):
        with pytest.raises(ValueError, match=re.escape(text)):
            parse_torque_limit(bad, 'x')
    assert clamp_torque(500.0, -300.0, (400.0, 200.0)) == ((400.0, -200.0), True)
    assert clamp_torque(5.0, -3.0, (400.0, 200.0)) == ((5.0, -3.0), False)
    assert clamp_torque(1e30, 0.0, None) == ((1e30, 0.0), False)


def test_plant_per_joint_limit():
    """Plant and BatchPlant clamp per joint; a scalar limit is both joints'."""
    plant = Plant(torque_limit=[400.0, 200.0])
    assert plant.step(1e6, -1e30) == (400.0, -200.0)
    plant.torque_limit = 50.0
    assert plant.torque_limit == (50.0, 50.0)
    batch = BatchPlant([Plant().params] * 2, torque_limit=(400.0, 200.0))
    assert np.array_equal(batch.step(np.array([[1e6, 1e6], [-1.0, -1e6]])),
                          [[400.0, 200.0], [-1.0, -200.0]])
    with pytest.raises(ValueError, match='torque_limit'):
        Plant(torque_limit=-1.0)


def test_fault_bounds_and_latch():
    """Non-finite or out-of-bounds state and torque are faults; the latch keeps the first."""
    assert state_fault((0.0, 1.0, -2.0, 3.0)) is None
    assert 'non-finite' in state_fault((math.nan, 0.0, 0.0, 0.0))
    assert '|q|' in state_fault((2e5, 0.0, 0.0, 0.0))
    assert '|dq|' in state_fault((0.0, 0.0, 0.0, -1e4))
    assert torque_fault((400.0, -200.0)) is None
    assert torque_fault((1e30, 0.0)) and torque_fault((math.inf, 0.0))
    latch = FaultLatch()
    assert latch.trip('first', 3) and not latch.trip('second', 4)
    assert latch.active and latch.reason == 'first' and latch.tick == 3 and latch.count == 1
    latch.clear()
    assert not latch.active and latch.reason is None and latch.count == 1


@pytest.mark.parametrize('name,value,text', [
    ('watchdog_timeout', math.nan, 'watchdog_timeout: must be finite'),
    ('watchdog_timeout', -1.0, 'watchdog_timeout: must be > 0'),
    ('watchdog_timeout', 0.0, 'watchdog_timeout: must be > 0'),
    ('command_timeout', -1.0, 'command_timeout: must be > 0'),
    ('command_timeout', math.inf, 'command_timeout: must be finite'),
    ('torque_limit', 'abc', 'torque_limit: expected a number'),
    ('torque_limit', -5.0, 'torque_limit: must be > 0'),
    ('watchdog_torque', [0.0, math.nan], r'watchdog_torque\[1\]: expected a finite number'),
    ('watchdog_torque', 'x', 'watchdog_torque: expected a list'),
    ('max_catch_up', 0, 'max_catch_up: must be >= 1'),
    ('max_catch_up', 2.5, 'max_catch_up: expected an integer'),
    ('mode', 'fast', 'mode: must be one of lockstep, realtime'),
    ('executor', 3, 'executor: must be one of'),
    ('realtime_priority', 100, 'realtime_priority: must be >= 0 and <= 99'),
    ('qos_depth', 0, 'qos_depth: must be >= 1'),
    ('exit_on_done', 'yes', 'exit_on_done: expected true or false'),
    ('cpu_affinity', [-1], r'cpu_affinity\[0\]: expected an integer >= 0'),
    ('start_requires_subscribers', [3], 'start_requires_subscribers: expected a list of str'),
    ('scenario_file', 5, 'scenario_file: expected a string'),
])
def test_parameter_schema_refuses_with_one_line(name, value, text):
    """Every refusal names the parameter and the reason, in one line."""
    with pytest.raises(ParameterError, match=text) as info:
        SPECS[name].validate(value)
    assert '\n' not in str(info.value)


def test_parameter_schema_defaults_and_normalisation():
    """The defaults pass; ints are floats where a float is meant; 0 / [] torque_limit: None."""
    values = validate_parameters({s.name: s.default for s in ARM_SIM_PARAMETERS})
    assert values['torque_limit'] is None and values['watchdog_torque'] == (0.0, 0.0)
    assert SPECS['command_timeout'].validate(2) == 2.0
    assert SPECS['torque_limit'].validate([]) is None
    assert SPECS['torque_limit'].validate([400, 200]) == (400.0, 200.0)
    assert SPECS['cpu_affinity'].validate(['0', 1]) == (0, 1)
    numeric = [s for s in ARM_SIM_PARAMETERS if s.kind in ('float', 'int', 'floats',
                                                           'torque_limit')]
    for spec in numeric:  # every numeric parameter refuses NaN and a string
        bad_nan = [math.nan] * (spec.length or 1) if spec.kind == 'floats' else math.nan
        with pytest.raises(ParameterError, match=spec.name):
            spec.validate(bad_nan)
        with pytest.raises(ParameterError, match=spec.name):
            spec.validate('abc')


def test_runtime_changes():
    """Only run-time parameters change while running; values are checked the same way."""
    assert validate_runtime_change('watchdog_timeout', 0.1) == 0.1
    assert validate_runtime_change('use_sim_time', True) is True
    with pytest.raises(ParameterError, match='mode: cannot change while running'):
        validate_runtime_change('mode', 'realtime')
    with pytest.raises(ParameterError, match='watchdog_timeout: must be finite'):
        validate_runtime_change('watchdog_timeout', math.nan)


def test_start_gate_parse_and_state_machine():
    """Entries parse; the gate opens settle s after it is met, or at its timeout."""
    assert parse_start_gate(['/a:2', '/b@rec', ' /c ', '']) == [
        ('/a:2', '/a', 2, None), ('/b@rec', '/b', 1, 'rec'), ('/c', '/c', 1, None)]
    for bad in ('/a:x', '/a:0', 'a', '/b@'):
        with pytest.raises(ValueError, match='start_requires_subscribers'):
            parse_start_gate([bad])
    gate = StartGate(['/a:2', '/b@rec'], settle=0.25)
    subs = {'/a': 1, '/b': []}
    missing = gate.missing(lambda t: subs[t], lambda t: subs[t])
    assert missing == ['/a:2', '/b@rec']
    assert not gate.update(missing, 0.0)
    subs.update({'/a': 2, '/b': ['rec']})
    assert gate.missing(lambda t: subs[t], lambda t: subs[t]) == []
    assert not gate.update([], 1.0) and not gate.update([], 1.2) and gate.update([], 1.25)
    assert [level for level, _ in gate.log] == ['info', 'info']
    timed = StartGate(['/a'], timeout=2.0)
    assert not timed.update(['/a'], 0.0) and timed.update(['/a'], 2.0)
    assert timed.log[-1][0] == 'warning' and not timed
    assert StartGate([]).update(['ignored'], 0.0)


def _default_data():
    with open(default_scenario_path(), encoding='utf-8') as f:
        return yaml.safe_load(f)


def test_scenario_torque_limit_default_scalar_list_null():
    """Absent: the default [400, 200]; a number; a list; null: none; a bad one names it."""
    data = _default_data()
    assert load_scenario().torque_limit == DEFAULT_TORQUE_LIMIT
    del data['plant']['torque_limit']
    assert scenario_from_dict(data).torque_limit == DEFAULT_TORQUE_LIMIT
    data['plant']['torque_limit'] = 300
    assert scenario_from_dict(data).torque_limit == (300.0, 300.0)
    data['plant']['torque_limit'] = [100, 50.5]
    assert scenario_from_dict(data).torque_limit == (100.0, 50.5)
    data['plant']['torque_limit'] = None
    assert scenario_from_dict(data).torque_limit is None
    data['plant']['torque_limit'] = [100, -1]
    with pytest.raises(ScenarioError, match=r'^plant\.torque_limit\[1\]: must be > 0'):
        scenario_from_dict(data)


@pytest.mark.parametrize('change,field', [
    ({'duration': 3601.0}, 'duration: magnitude must be <= 3600'),
    ({'duration': 1e308}, 'duration'),
    ({'dt': 1e-12}, 'dt: must be >= 1e-05'),
    ({'dt': 0.5}, 'dt: magnitude must be <= 0.1'),
    ({'duration': 3600.0, 'dt': 1e-5}, f'duration: .* more than {MAX_STEPS}'),
    ({'initial_state': {'position': [1e9, 0.0], 'velocity': [0.0, 0.0]}},
     r'initial_state\.position\[0\]: magnitude'),
    ({'model_error': 10 ** 400}, 'model_error: must be finite'),
])
def test_scenario_bounds_name_the_field(change, field):
    """Duration, dt, ticks and magnitudes are bounded; the error starts with the field."""
    data = _default_data()
    data.update(change)
    with pytest.raises(ScenarioError, match='^' + field):
        scenario_from_dict(data)


@pytest.mark.parametrize('raw,text', [
    (b'\xff\xfe\x00garbage', 'not UTF-8'),
    (b'name: [unclosed', 'not valid YAML'),
    (b'- just\n- a list\n', 'scenario: expected a mapping'),
    (b'', 'scenario: expected a mapping'),
    (b'[' * 5000 + b']' * 5000, 'not'),
    (b'x: ' + b'9' * 5000, 'not a usable YAML file'),
    (b'name: !!python/object:os.system x', 'not valid YAML'),
])
def test_malformed_scenario_files_are_scenario_errors(tmp_path, raw, text):
    """Random bytes, non-UTF-8, non-mapping, deep or huge YAML: a ScenarioError, one line."""
    path = tmp_path / 's.yaml'
    path.write_bytes(raw)
    with pytest.raises(ScenarioError, match=text) as info:
        load_scenario(str(path))
    assert str(info.value).startswith(str(path)) and '\n' not in str(info.value)
    with pytest.raises(ScenarioError):
        scenario_from_text(raw)


def test_scenario_error_format_kept(tmp_path):
    """The field path format of the existing errors stays (reference[1].sines[0].amplitude)."""
    data = _default_data()
    del data['reference'][1]['sines'][0]['amplitude']
    path = tmp_path / 's.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r': reference\[1\]\.sines\[0\]\.amplitude: missing$'):
        load_scenario(str(path))
    with pytest.raises(ScenarioError, match='cannot read scenario file'):
        load_scenario(str(tmp_path / 'missing.yaml'))


def test_shipped_params_file_follows_the_schema():
    """config/arm_sim.yaml: every key is a schema parameter (or use_sim_time) and valid."""
    import os
    path = os.path.join(os.path.dirname(__file__), '..', 'config', 'arm_sim.yaml')
    with open(path, encoding='utf-8') as f:
        values = yaml.safe_load(f)['arm_sim']['ros__parameters']
    assert set(values) - {'use_sim_time'} <= set(SPECS)
    validated = validate_parameters(values)
    for name, value in values.items():
        if name in SPECS and SPECS[name].kind in ('float', 'int', 'bool', 'str', 'choice'):
            assert validated[name] == value, name
