"""ros_benchmark's options: the checkpoint of ddpg_nnftsmc and the CPU time per lockstep tick."""

import subprocess
import sys

from nnftsmc_ros.tools import ros_benchmark
import pytest

pytestmark = pytest.mark.unit


def test_a_missing_checkpoint_is_a_usage_error_before_any_run(capsys):
    with pytest.raises(SystemExit) as exit_info:
        ros_benchmark.main(['--law', 'ddpg_nnftsmc', '--checkpoint', '/no/such.npz'])
    assert exit_info.value.code == 2
    assert 'checkpoint /no/such.npz does not exist' in capsys.readouterr().err


def test_children_cpu_counts_a_finished_childs_cpu_time():
    before = ros_benchmark._children_cpu()
    subprocess.run([sys.executable, '-c', 'sum(i * i for i in range(3_000_000))'], check=True)
    assert ros_benchmark._children_cpu() > before
