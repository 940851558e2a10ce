"""The shipped params files: controller.yaml mirrors DEFAULT_GAINS, both are params files."""

import os

from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
import pytest
import yaml

pytestmark = pytest.mark.unit

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config')


def _params(name):
    with open(os.path.join(CONFIG, f'{name}.yaml'), 'r', encoding='utf-8') as f:
        data = yaml.safe_load(f)
    assert list(data) == [name]
    return data[name]['ros__parameters']


def test_controller_gains_mirror_default_gains():
    """Every law and gain of DEFAULT_GAINS is in controller.yaml, same value, same type."""
    params = _params('controller')
    for law, gains in DEFAULT_GAINS.items():
        assert params[law] == gains, law
        for key, value in gains.items():
            assert type(params[law][key]) is type(value), f'{law}.{key}'
        assert validate_gains(law, params[law]) == validate_gains(law)
    assert params['control_law'] in DEFAULT_GAINS


def test_arm_sim_file():
    """arm_sim.yaml names a known mode and the default scenario."""
    params = _params('arm_sim')
    assert params['mode'] in ('lockstep', 'realtime')
    assert params['scenario_file'] == ''
    assert len(params['watchdog_torque']) == 2
