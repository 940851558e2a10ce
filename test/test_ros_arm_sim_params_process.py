"""The arm_sim executable refuses a bad parameter: exit 1, one reason, no traceback."""

import subprocess

from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens as stop_processes
import pytest

pytestmark = pytest.mark.processes

BAD = [
    ('watchdog_timeout:=.nan', 'watchdog_timeout: must be finite'),
    ('watchdog_timeout:=-1', 'watchdog_timeout: must be > 0'),
    ('command_timeout:=-1', 'command_timeout: must be > 0'),
    ('torque_limit:=abc', 'torque_limit: expected a number'),
    ('max_catch_up:=0', 'max_catch_up: must be >= 1'),
]


def test_bad_parameters_at_start_exit_1_with_the_reason(tmp_path):
    """Each bad value: 'cannot start: ... reason', exit code 1, no Traceback (in parallel)."""
    argv, env = node_command('arm_sim')
    procs = []
    try:
        for arg, _ in BAD:
            procs.append(subprocess.Popen(argv + ['--ros-args', '-p', arg],
                                          env=ros_environment(env), stdout=subprocess.PIPE,
                                          stderr=subprocess.STDOUT, start_new_session=True))
        results = []
        for p in procs:
            out, _ = p.communicate(timeout=60)
            results.append((p.returncode, out.decode(errors='replace')))
    finally:
        stop_processes(procs, grace=2.0)
    for (arg, reason), (code, out) in zip(BAD, results):
        assert code == 1, (arg, code, out)
        assert 'cannot start' in out and reason in out, (arg, out)
        assert 'Traceback' not in out, (arg, out)
        lines = [line for line in out.splitlines() if 'cannot start' in line]
        assert len(lines) == 1, (arg, out)
