"""tools/step_timing: ControllerStep's tick on the plant, timed; the same torques every run."""

import hashlib
import os

import numpy as np
import pytest

pytestmark = pytest.mark.unit

PANDA = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'config', 'scenarios',
                     'panda_default.yaml')


def test_the_stubbed_law_sends_zeros_and_runs_repeat():
    """--stub-law: every torque is 0 (the hash of zeros); two runs give one hash."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.tools.step_timing import time_steps
    scenario = load_scenario(None)
    us, digest = time_steps(scenario, 'nnftsmc', 20, stub_law=True)
    zeros = hashlib.sha256()
    for _ in range(20):
        zeros.update(np.zeros(2).tobytes())
    assert digest == zeros.hexdigest() and us > 0.0
    _, real = time_steps(scenario, 'nnftsmc', 20)
    assert real != digest and time_steps(scenario, 'nnftsmc', 20)[1] == real


def test_seven_joints_and_the_printed_line(capsys):
    """Panda: the effort goes back each tick; the line names the law, median and one hash."""
    from nnftsmc_ros.tools.step_timing import main
    assert main(['--scenario', PANDA, '--law', 'tde_nnftsmc', '--ticks', '20',
                 '--repeat', '2']) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith('tde_nnftsmc: step thread CPU ') and 'median of 2' in out
    assert out.split('sha256 ')[1].count('/') == 0  # both runs sent the same torques
    for bad, words in ((['--ticks', '0'], 'at least 1'),
                       (['--scenario', '/nonexistent.yaml'], 'cannot read scenario file'),
                       (['--checkpoint', PANDA], 'checkpoint')):
        with pytest.raises(SystemExit) as info:
            main(bad)
        assert info.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert words in err[-1] and 'Traceback' not in '\n'.join(err), err
