"""The controller's ``saturation`` parameter: which output stage the tick logic's law gets."""

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
from nnftsmc_ros.control.parameters import check_value, PARAMETERS
from nnftsmc_ros.control.step import ControllerStep
from nnftsmc_ros.package_files import find_shipped_file
import pytest

pytestmark = pytest.mark.unit

GAINS = {law: validate_gains(law) for law in DEFAULT_GAINS}


@pytest.fixture(scope='module')
def panda():
    return load_scenario(find_shipped_file('config', 'scenarios', 'panda_default.yaml'))


def test_the_parameter_takes_the_stages_or_empty_and_refuses_the_rest_in_one_line():
    assert PARAMETERS['saturation'].default == ''
    for value in ('', 'clamp', 'scale', 'allocate'):
        assert check_value('saturation', value) == value
    for bad in ('Allocate', 'none', 1.0, True):
        with pytest.raises(ValueError, match='saturation') as info:
            check_value('saturation', bad)
        assert '\n' not in str(info.value)
    with pytest.raises(ValueError, match="one of '', clamp, scale, allocate$"):
        check_value('saturation', 'none')  # the empty choice is named, not left blank


@pytest.mark.parametrize('value, expected', [('', 'allocate'), ('clamp', 'clamp'),
                                             ('scale', 'scale'), ('allocate', 'allocate')])
def test_panda_ddpg_law_gets_the_stage_asked_for_or_the_arms_default(panda, value, expected):
    step = ControllerStep(panda, 'ddpg_nnftsmc', GAINS, saturation=value)
    assert step.law.saturation == expected


def test_tde_law_takes_a_stage_and_the_laws_without_one_keep_the_clamp(panda):
    assert ControllerStep(panda, 'tde_nnftsmc', GAINS).law.saturation == 'clamp'
    assert ControllerStep(panda, 'tde_nnftsmc', GAINS,
                          saturation='scale').law.saturation == 'scale'
    step = ControllerStep(panda, 'nnftsmc', GAINS, saturation='allocate')
    assert not hasattr(step.law, 'saturation')  # no stage: the plant's clamp, as before
    assert not hasattr(step._fallback(), 'saturation')  # the too-slow-loop fallback too


def test_the_paper_arm_refuses_a_stage_in_one_line():
    assert ControllerStep(load_scenario(), 'ddpg_nnftsmc', GAINS).law.saturation == 'clamp'
    with pytest.raises(ValueError, match='needs a URDF arm') as info:
        ControllerStep(load_scenario(), 'ddpg_nnftsmc', GAINS, saturation='allocate')
    assert '\n' not in str(info.value)
