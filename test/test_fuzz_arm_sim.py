"""
Property-based fuzzing (hypothesis) of arm_sim's inputs: command contents and scenario files.

- Any sequence of command contents (any length, NaN, Inf, 1e308, subnormals) in lockstep or
  real time: nothing raises, every state the core gives out is finite and within the fault
  bounds, every applied torque within the limit, and every command is counted once.
- Any bytes, any YAML text and any mutation of the default scenario: the loader returns a
  Scenario or raises ScenarioError, nothing else.
"""

from dataclasses import replace
import math

from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros.arm.limits import MAX_POSITION, MAX_VELOCITY
from nnftsmc_ros.arm.scenario import (default_scenario_path, load_scenario, scenario_from_dict,
                                      scenario_from_text, ScenarioError)
from nnftsmc_ros.arm.sim_loop import ArmSimCore
import pytest
import yaml

pytestmark = pytest.mark.unit

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
BASE = load_scenario()

floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e6, -1e6, 1e30, 1e308, -1e308, 5e-324, 399.999, 400.0, 200.0,
                     float('nan'), float('inf'), float('-inf')]),
    st.floats(-1e3, 1e3))
commands = st.lists(st.lists(floats, min_size=0, max_size=4), min_size=1, max_size=40)


def _check_output(core):
    (q1, q2), (dq1, dq2), (tau1, tau2) = core.state()
    assert all(math.isfinite(v) for v in (q1, q2, dq1, dq2, tau1, tau2))
    assert abs(q1) <= MAX_POSITION and abs(q2) <= MAX_POSITION
    assert abs(dq1) <= MAX_VELOCITY and abs(dq2) <= MAX_VELOCITY
    limit = core.plant.torque_limit
    if limit is not None:
        assert abs(tau1) <= limit[0] and abs(tau2) <= limit[1]


@pytest.mark.parametrize('limit', ['default', None])
@SETTINGS
@given(data=commands)
def test_lockstep_commands_never_poison_the_state(limit, data):
    """Lockstep: any commands -> finite, bounded states; each command counted exactly once."""
    sc = replace(BASE, duration=0.05) if limit == 'default' else replace(
        BASE, duration=0.05, torque_limit=None)
    core = ArmSimCore(sc, 'lockstep', watchdog_torque=(1.0, -1.0))
    core.start(0.0)
    core.published(0.0)
    for i, cmd in enumerate(data):
        now = 1e-3 * (i + 1)
        action = core.command(cmd, now)
        _check_output(core)
        if action is not None:
            core.published(now)
    c = core.counters
    assert (c['commands'] + c['rejected_length'] + c['rejected_nonfinite']
            + c['ignored_not_running']) == len(data)
    valid = [d for d in data if len(d) == 2 and all(math.isfinite(v) for v in d)]
    assert core.k == min(len(valid) - c['ignored_not_running'], sc.steps) or core.done


@SETTINGS
@given(data=commands, gaps=st.lists(st.floats(0.0, 0.02), min_size=1, max_size=40))
def test_realtime_commands_and_timing_never_poison_the_state(data, gaps):
    """Real time, commands at random moments: finite bounded states, the run goes on."""
    core = ArmSimCore(replace(BASE, duration=0.2), 'realtime', watchdog_timeout=0.005)
    core.start(0.0)
    core.published(0.0)
    now = 0.0
    for cmd, gap in zip(data, gaps * (len(data) // len(gaps) + 1)):
        core.command(cmd, now)
        now += gap
        if core.realtime_tick(now) is not None:
            core.published(now)
        _check_output(core)
    assert core.k >= 1 or now < 0.001


@SETTINGS
@given(raw=st.binary(max_size=2000))
def test_scenario_bytes_only_scenario_error(raw):
    """Random bytes: a Scenario or a ScenarioError."""
    try:
        scenario_from_text(raw)
    except ScenarioError as exc:
        assert '\n' not in str(exc)


yaml_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=10),
              st.sampled_from([10 ** 400, -(10 ** 30), 1e308, 3601.0, 1e-12, 0.001, 10.0])),
    lambda children: st.one_of(st.lists(children, max_size=4),
                               st.dictionaries(st.text(max_size=8), children, max_size=4)),
    max_leaves=20)

with open(default_scenario_path(), encoding='utf-8') as f:
    DEFAULT_DATA = yaml.safe_load(f)
PATHS = [('name',), ('duration',), ('dt',), ('model_error',), ('initial_state',),
         ('initial_state', 'position'), ('initial_state', 'velocity'), ('reference',),
         ('reference', 0), ('reference', 1, 'sines'), ('reference', 0, 'sines', 0),
         ('reference', 0, 'sines', 0, 'amplitude'), ('reference', 1, 'offset'), ('plant',),
         ('plant', 'torque_limit'), ('plant', 'payload_scale'), ('plant', 'friction'),
         ('plant', 'disturbance_amplitude'), ('extra',)]


def _mutated(path, value):
    data = yaml.safe_load(yaml.safe_dump(DEFAULT_DATA))
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


@SETTINGS
@given(path=st.sampled_from(PATHS), value=yaml_values)
def test_scenario_mutations_only_scenario_error(path, value):
    """One field of the default replaced by anything: a Scenario or a ScenarioError."""
    try:
        sc = scenario_from_dict(_mutated(path, value))
    except ScenarioError:
        return
    assert 0 < sc.steps <= 3_600_000 and 1e-5 <= sc.dt <= 0.1


@SETTINGS
@given(value=yaml_values)
def test_scenario_yaml_text_only_scenario_error(tmp_path_factory, value):
    """Any YAML document (dumped from random values) as a file: a ScenarioError at most."""
    path = tmp_path_factory.mktemp('fuzz') / 's.yaml'
    path.write_text(yaml.safe_dump(value), encoding='utf-8')
    with pytest.raises(ScenarioError):
        load_scenario(str(path))
