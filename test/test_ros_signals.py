"""
Stopping the nodes: SIGINT at any moment of their life, and a bad parameter at start.

The installed executables (or ``python -m``) as separate processes; each test stops every
process it started, also when it fails.
"""

import os
import signal
import subprocess
import threading
import time

from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens as stop_processes
import pytest

pytestmark = pytest.mark.processes

#: s; a stopping node that uses no CPU time for this long is hung (killed, the test fails).
STALLED = 15.0
#: s; the bound on any one wait of this module, however busy the machine.
LIMIT = 300.0


def _start(node, args=()):
    argv, env = node_command(node)
    proc = subprocess.Popen(argv + ['--ros-args'] + list(args), env=ros_environment(env),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    proc.lines = []
    proc.reader = threading.Thread(target=lambda: proc.lines.extend(
        iter(lambda: proc.stdout.readline().decode(errors='replace'), '')), daemon=True)
    proc.reader.start()
    return proc


def _cpu_seconds(pid):
    """Return the CPU time (user + system, s) process ``pid`` used so far, None if gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rpartition(')')[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _wait_progressing(procs, done, stalled=STALLED, limit=LIMIT):
    """
    Wait until ``done()``; return whether it came.

    Gives up when a process of ``procs`` still running used no CPU time for ``stalled`` s (a
    hang: a starting node under load is slow, but it works), or after ``limit`` s.  A
    deadline from measured progress instead of a fixed one: under a heavy load (24 on two
    cores) the imports alone took more than 15 s.
    """
    end = time.monotonic() + limit
    last = {p.pid: (_cpu_seconds(p.pid), time.monotonic()) for p in procs}
    while not done():
        now = time.monotonic()
        if now > end:
            return False
        for p in procs:
            cpu = _cpu_seconds(p.pid) if p.poll() is None else None
            if cpu is None:
                continue
            if cpu != last[p.pid][0]:
                last[p.pid] = (cpu, now)
            elif now - last[p.pid][1] > stalled:
                return False
        time.sleep(0.05)
    return True


def _finish(procs):
    """Return [(returncode, output)] once all exited; kill those that hang (no CPU use)."""
    try:
        _wait_progressing(procs, lambda: all(p.poll() is not None for p in procs))
    finally:
        stop_processes(procs, grace=2.0)
    results = []
    for p in procs:
        p.reader.join(timeout=10.0)
        results.append((p.returncode, ''.join(p.lines)))
    return results


def test_bad_control_law_at_start_exits_1_with_the_reason():
    """control_law:=bogus: the controller refuses to start, says why, exits 1, no traceback."""
    [(code, out)] = _finish([_start('controller', ['-p', 'control_law:=bogus'])])
    assert code == 1, out
    assert 'cannot start' in out and "control_law 'bogus' is not one of" in out, out
    assert 'Traceback' not in out and 'KeyError' not in out, out


#: The first line each node logs once it exists (its constructor ran: imports done).
STARTED = {'arm_sim': 'arm_sim: scenario', 'controller': 'controller: law'}


def _commands_seen(ros):
    """Subscribe to the controller's commands in ``ros``; return the list they go to."""
    from nnftsmc_ros.names import COMMANDS_TOPIC
    from nnftsmc_ros.ros.qos import stream_qos
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    seen = []
    node = ros.add(Node('sigint_observer', context=ros.context))
    node.create_subscription(Float64MultiArray, COMMANDS_TOPIC, seen.append, stream_qos(10))
    return seen


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_sigint_at_any_moment_exits_0(ros, mode):
    """
    SIGINT while importing, while starting and while running: both nodes exit 0.

    The moments are observed, not slept for (fixed sleeps hit other phases than meant under
    load): 'importing' 0.3 s after the start; 'starting' once both nodes logged their first
    line; 'running' once this test saw three commands on the controller's topic (the loop
    runs; arm_sim then says it stops at a tick > 0).  Waits end on measured progress
    (:func:`_wait_progressing`), not on a fixed time.
    """
    seen = _commands_seen(ros)
    for phase in ('importing', 'starting', 'running'):
        # The last phase's commands may still wait in this subscription's queue (depth 10;
        # nothing spun it then): take them all before counting the new nodes' commands, or
        # 'running' could see 3 old ones while the new arm_sim is still importing.
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < 0.2:
            before = len(seen)
            ros.executor.spin_once(timeout_sec=0.02)
            if len(seen) != before:
                quiet_since = time.monotonic()
        seen.clear()
        procs = [_start('arm_sim', ['-p', f'mode:={mode}']), _start('controller')]
        try:
            if phase == 'importing':
                time.sleep(0.3)
            elif phase == 'starting':
                assert _wait_progressing(procs, lambda: all(
                    any(STARTED[n] in line for line in p.lines)
                    for n, p in zip(('arm_sim', 'controller'), procs))), \
                    ''.join(procs[0].lines + procs[1].lines)[-3000:]
            else:
                def running():  # 3 answers: arm_sim took at least one (k > 0)
                    ros.executor.spin_once(timeout_sec=0.01)
                    return len(seen) >= 3
                assert _wait_progressing(procs, running), \
                    ''.join(procs[0].lines + procs[1].lines)[-3000:]
            for p in procs:
                p.send_signal(signal.SIGINT)
        finally:
            results = _finish(procs)
        for (code, out), name in zip(results, ('arm_sim', 'controller')):
            assert code == 0, (mode, phase, name, code, out[-2000:])
            assert 'Traceback' not in out, (mode, phase, name, out[-2000:])
        if phase == 'running':
            stop = [line for line in results[0][1].splitlines() if 'stopping at tick' in line]
            assert stop and 'stopping at tick 0,' not in stop[0], results[0][1][-2000:]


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
