"""
Stopping the nodes: SIGINT at any moment of their life, and a bad parameter at start.

The installed executables (or ``python -m``) as separate processes; each test stops every
process it started, also when it fails.
"""

import signal
import subprocess
import time

from nnftsmc_ros.tools.launch import node_command, ros_environment
from nnftsmc_ros.tools.procs import stop_popens as stop_processes
import pytest

pytestmark = pytest.mark.processes


def _start(node, args=()):
    argv, env = node_command(node)
    return subprocess.Popen(argv + ['--ros-args'] + list(args), env=ros_environment(env),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _finish(procs, timeout=15.0):
    """Return [(returncode, output)]; kill what does not exit within ``timeout`` s."""
    results = []
    try:
        for p in procs:
            try:
                out, _ = p.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                out, _ = p.communicate()
            results.append((p.returncode, out.decode(errors='replace')))
    finally:
        stop_processes(procs, grace=2.0)
    return results


def test_bad_control_law_at_start_exits_1_with_the_reason():
    """control_law:=bogus: the controller refuses to start, says why, exits 1, no traceback."""
    [(code, out)] = _finish([_start('controller', ['-p', 'control_law:=bogus'])], 30.0)
    assert code == 1, out
    assert 'cannot start' in out and "control_law 'bogus' is not one of" in out, out
    assert 'Traceback' not in out and 'KeyError' not in out, out


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_sigint_at_any_moment_exits_0(mode):
    """SIGINT while importing, while starting and while running: both nodes exit 0."""
    for delay in (0.3, 1.0, None):  # None: once the loop runs (the controller answered)
        procs = [_start('arm_sim', ['-p', f'mode:={mode}']), _start('controller')]
        try:
            if delay is None:
                time.sleep(2.5)  # imports + discovery; the loop then runs (1 kHz / lockstep)
            else:
                time.sleep(delay)
            for p in procs:
                p.send_signal(signal.SIGINT)
        finally:
            results = _finish(procs)
        for (code, out), name in zip(results, ('arm_sim', 'controller')):
            assert code == 0, (mode, delay, name, code, out[-2000:])
            assert 'Traceback' not in out, (mode, delay, name, out[-2000:])


def test_realtime_helpers_fall_back_cleanly():
    """cpu_affinity and SCHED_FIFO (in a child: it changes the scheduling of all threads)."""
    code = ('import os\n'
            'from nnftsmc_ros.ros.runtime import apply_cpu_affinity, set_realtime_priority\n'
            'class N:\n'
            '    def get_logger(self):\n'
            '        class L:\n'
            '            info = warning = staticmethod(print)\n'
            '        return L()\n'
            'cpus = sorted(os.sched_getaffinity(0))\n'
            'assert apply_cpu_affinity(N(), [cpus[0]])\n'
            'assert sorted(os.sched_getaffinity(0)) == [cpus[0]]\n'
            'assert not apply_cpu_affinity(N(), [])\n'
            'assert not apply_cpu_affinity(N(), [4096])\n'
            'got = set_realtime_priority(N(), 10)\n'
            'assert got in ("fifo", "nice", None)\n'
            'if got == "fifo":\n'
            '    assert os.sched_getscheduler(0) == os.SCHED_FIFO\n'
            'print("OK", got)\n')
    import sys
    out = subprocess.run([sys.executable, '-c', code], env=ros_environment(
        {'PYTHONPATH': node_command('arm_sim')[1].get('PYTHONPATH', '')}),
        capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'OK' in out.stdout, out.stdout + out.stderr
