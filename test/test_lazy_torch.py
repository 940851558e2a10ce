"""
A trainer reads and checks its parameters before it imports torch (about 4 s of CPU).

The trainer node's module, the online trainer's core and the DDPG hyper-parameters import
no torch; a trainer refusing a parameter exits without having imported it; the first
OnlineTrainer (its agents) imports it.  Each check runs in a fresh interpreter, since this
one may have imported torch already.
"""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.unit


def run_python(code):
    """Run ``code`` in a fresh interpreter; return its stdout (assert it exited 0)."""
    out = subprocess.run([sys.executable, '-c', code], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_online_core_and_config_import_no_torch():
    out = run_python(
        'import sys\n'
        'from nnftsmc_ros.learning.online import ONLINE_DDPG, OnlineConfig\n'
        'from nnftsmc_ros.learning.ddpg_config import DDPGConfig\n'
        'OnlineConfig().validate()\n'
        'print("torch" in sys.modules, type(ONLINE_DDPG) is DDPGConfig)\n')
    assert out.split() == ['False', 'True']


def test_agent_reexports_the_same_config():
    out = run_python(
        'from nnftsmc_ros.learning import agent, ddpg_config\n'
        'print(agent.DDPGConfig is ddpg_config.DDPGConfig,'
        ' agent.CRITIC_HIDDEN is ddpg_config.CRITIC_HIDDEN)\n')
    assert out.split() == ['True', 'True']


def test_the_online_trainer_imports_torch_when_it_builds_its_agents():
    out = run_python(
        'import sys\n'
        'from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer\n'
        'before = "torch" in sys.modules\n'
        'core = OnlineTrainer(OnlineConfig(), "", "")\n'
        'print(before, "torch" in sys.modules, len(core.agents), core.weights().n_joints)\n')
    assert out.split() == ['False', 'True', '2', '2']


@pytest.mark.ros
def test_a_trainer_refusing_a_parameter_never_imports_torch():
    out = run_python(
        'import sys\n'
        'import rclpy\n'
        'from nnftsmc_ros.nodes.trainer import Trainer\n'
        'from rclpy.parameter import Parameter\n'
        'rclpy.init(args=[])\n'
        'try:\n'
        '    Trainer(parameter_overrides=[Parameter("guard", value="nonsense")])\n'
        'except ValueError as exc:\n'
        '    print("refused:", exc)\n'
        'rclpy.shutdown()\n'
        'print("torch" in sys.modules)\n')
    lines = out.strip().splitlines()
    assert lines[0].startswith('refused: guard must be one of'), out
    assert lines[-1] == 'False', out


def test_fleet_help_imports_no_torch():
    out = run_python(
        'import contextlib, io, sys\n'
        'from nnftsmc_ros.tools import fleet\n'
        'with contextlib.redirect_stdout(io.StringIO()) as text:\n'
        '    try:\n'
        '        fleet.main(["--help"])\n'
        '    except SystemExit as exc:\n'
        '        code = exc.code\n'
        'print(code, "--actors" in text.getvalue(), "torch" in sys.modules)\n')
    assert out.split() == ['0', 'True', 'False']
