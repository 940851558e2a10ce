"""Unit tests of the controller's parameter schema and validation (no rclpy)."""

import math

from nnftsmc_ros.control.controllers import DEFAULT_GAINS, LAW_NAMES
from nnftsmc_ros.control.parameters import (check_start, check_value, gain_parameters,
                                            PARAMETERS, plan_changes)
import pytest

pytestmark = pytest.mark.unit

NUMERIC = [name for name, spec in PARAMETERS.items()
           if isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool)]


def defaults():
    values = {name: spec.default for name, spec in PARAMETERS.items()}
    values.update(gain_parameters())
    return values


def test_schema_covers_the_gains_and_defaults_are_valid():
    names = [name for name, _ in gain_parameters()]
    assert len(names) == sum(len(g) for g in DEFAULT_GAINS.values())
    settings, gains = check_start(defaults())
    assert settings['control_law'] in LAW_NAMES and gains == {
        law: dict(g, **({'nodes': int(g['nodes'])} if 'nodes' in g else {}))
        for law, g in DEFAULT_GAINS.items()}
    assert set(settings) == set(PARAMETERS)


@pytest.mark.parametrize('name', NUMERIC)
def test_every_numeric_parameter_refuses_nan_wrong_types_and_range(name):
    spec = PARAMETERS[name]
    assert check_value(name, spec.default) == spec.default
    for bad in (math.nan, math.inf, -math.inf, 'abc', True, None, [1.0]):
        with pytest.raises(ValueError, match=name) as info:
            check_value(name, bad)
        assert '\n' not in str(info.value)
    if spec.low is not None:
        with pytest.raises(ValueError, match=r'must be in \['):
            check_value(name, type(spec.default)(spec.low) - 1)
    if spec.high is not None:
        with pytest.raises(ValueError, match=r'must be in \['):
            check_value(name, type(spec.default)(spec.high) * 2 + 1)
    if isinstance(spec.default, int):
        with pytest.raises(ValueError, match='an integer'):
            check_value(name, 1.5)
    else:
        assert check_value(name, 1) == 1.0 and isinstance(check_value(name, 1), float)


def test_timer_period_floor():
    assert check_value('diagnostics_period', 0.0) == 0.0
    assert check_value('diagnostics_period', 0.01) == 0.01
    with pytest.raises(ValueError, match='0 or at least 0.01'):
        check_value('diagnostics_period', 1e-6)


def test_strings_bools_lists():
    with pytest.raises(ValueError, match="control_law 'pid' is not one of"):
        check_value('control_law', 'pid')
    with pytest.raises(ValueError, match='executor'):
        check_value('executor', 'multi')
    with pytest.raises(ValueError, match='a bool'):
        check_value('publish_state', 1)
    with pytest.raises(ValueError, match='a string'):
        check_value('checkpoint', 3)
    assert check_value('cpu_affinity', [0, 1]) == [0, 1]
    for bad in ([-1], ['a'], [1.5], 'x'):
        with pytest.raises(ValueError, match='cpu_affinity'):
            check_value('cpu_affinity', bad)


def test_check_start_refuses_bad_gains_and_settings():
    cases = (('nnftsmc.kd', 1e6, 'nnftsmc.kd'), ('rbf_smc.nodes', 10**6, 'nodes'),
             ('nnftsmc.eta', 2.5, 'eta'), ('max_state_age', math.nan, 'finite'),
             ('control_law', 'bogus', 'control_law'))
    for name, value, match in cases:
        values = defaults()
        values[name] = value
        with pytest.raises(ValueError, match=match):
            check_start(values)


def test_plan_changes():
    gains = check_start(defaults())[1]
    plan = plan_changes('nnftsmc', gains, {'nnftsmc.kd': 100.0, 'use_sim_time': True,
                                           'max_state_age': 0.5, 'checkpoint': ''})
    assert not plan.rebuild and plan.gains_changed and plan.gains['nnftsmc']['kd'] == 100.0
    assert plan.settings == {'max_state_age': 0.5} and plan.checkpoint == ''
    assert gains['nnftsmc']['kd'] == 160.0  # the input is not changed
    plan = plan_changes('nnftsmc', gains, {'tsmc.kd': 100.0})
    assert not plan.rebuild and not plan.gains_changed
    assert plan_changes('nnftsmc', gains, {'control_law': 'tsmc'}).rebuild
    assert plan_changes('rbf_smc', gains, {'rbf_smc.width': 5.0}).rebuild
    assert not plan_changes('rbf_smc', gains, {'rbf_smc.kv': 5.0}).rebuild
    with pytest.raises(ValueError, match='eta'):
        plan_changes('nnftsmc', gains, {'nnftsmc.kd': 100.0, 'nnftsmc.eta': 3.0})
