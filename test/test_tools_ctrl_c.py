"""
Issue 25 item 3: Ctrl-C ends every verb at once, exit code 130, whatever it is doing.

``nnftsmc echo /joint_states`` against a node publishing at about 1 kHz, SIGINT at random
moments (while it starts, waits for the topic, prints), ten tries; then the other ROS verbs.
Before, 22 tries gave 2 pybind11 conversion errors (exit 1), 1 AttributeError of a Task and
1 SIGINT ignored for ten minutes, exit codes among 0, 1 and 130.
"""

import os
import random
import signal
import subprocess
import sys
import threading
import time

from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens
import pytest

pytestmark = pytest.mark.processes

TOPIC = '/h25_ctrl_c/joint_states'

PUBLISHER = f"""
import rclpy, time
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('h25_ctrl_c_publisher')
pub = node.create_publisher(JointState, {TOPIC!r}, 10)
msg = JointState(name=['joint1', 'joint2'], position=[0.1, 0.2], velocity=[0.0, 0.0])
def tick():
    msg.position[0] += 1e-3
    pub.publish(msg)
node.create_timer(0.001, tick)
print('publishing', flush=True)
rclpy.spin(node)
"""


def nnftsmc():
    """Return the argv of the installed ``nnftsmc`` (else python -m the cli) and its env."""
    argv, env = node_command('arm_sim')
    exe = os.path.join(os.path.dirname(argv[0]), 'nnftsmc')
    if len(argv) == 1 and os.access(exe, os.X_OK):
        return [exe], ros_environment(env)
    return [sys.executable, '-m', 'nnftsmc_ros.tools.cli'], ros_environment(env)


@pytest.fixture(scope='module')
def publisher_process():
    """
    Start a separate process publishing JointState on TOPIC every millisecond.

    One for the module: every test only needs the topic live (its verbs are processes of
    their own), so the nine tests share it instead of starting nine.
    """
    proc = subprocess.Popen([sys.executable, '-c', PUBLISHER], env=ros_environment(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == b'publishing'
        # Its later output (a warning) is read away, so a full pipe never stalls it.
        threading.Thread(target=proc.stdout.read, daemon=True).start()
        yield proc
    finally:
        stop_popens([proc], grace=3.0)


@pytest.fixture
def publisher(publisher_process):
    """Return the module's publisher, still publishing when the test starts."""
    assert publisher_process.poll() is None, ('the publisher exited',
                                              publisher_process.returncode)
    return publisher_process


def interrupt(argv, env, delay, wait_output=False, timeout=15.0):
    """Start argv, SIGINT it after ``delay`` s (after its first line); return (code, err, s)."""
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        if wait_output:
            assert proc.stdout.readline(), proc.stderr.read().decode()
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None, 'still running %g s after SIGINT' % timeout, timeout
        return proc.returncode, err.decode(errors='replace'), time.monotonic() - sent
    finally:
        stop_popens([proc], grace=2.0)


def check(result, what):
    code, err, seconds = result
    assert code == 130, (what, code, err)
    assert 'Traceback' not in err and 'Unable to convert' not in err, (what, err)
    assert 'AttributeError' not in err, (what, err)
    assert seconds < 10.0, (what, seconds)


def test_echo_sigint_at_random_moments_exits_130(publisher):
    argv, env = nnftsmc()
    rng = random.Random(25)
    echo = argv + ['echo', TOPIC, '--timeout', '60']
    for attempt in range(10):
        printing = attempt % 2 == 0  # half while printing, half while starting or waiting
        delay = rng.uniform(0.0, 0.5) if printing else rng.uniform(0.0, 3.0)
        check(interrupt(echo, env, delay, wait_output=printing), (attempt, printing, delay))


def test_repeated_sigints_while_printing_exit_130(publisher):
    argv, env = nnftsmc()
    proc = subprocess.Popen(argv + ['echo', TOPIC], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        assert proc.stdout.readline()
        for _ in range(5):
            proc.send_signal(signal.SIGINT)
            time.sleep(0.01)
        out, err = proc.communicate(timeout=15)
        check((proc.returncode, err.decode(errors='replace'), 0.0), 'five SIGINTs')
    finally:
        stop_popens([proc], grace=2.0)


@pytest.mark.parametrize('verb', [
    ['topic', 'hz', TOPIC], ['topic', 'echo', TOPIC],
    ['topic', 'info', '/h25_never', '--timeout', '60'],
    ['param', 'list', '/h25_never_node', '--timeout', '60'],
    ['param', 'get', '/h25_never_node', 'x', '--timeout', '60'],
    ['plot', f'{TOPIC}/position[0]', '--duration', '60', '--output', 'OUT'],
    ['echo', '/h25_never', '--timeout', '60']])
def test_ros_verbs_exit_130_on_sigint(publisher, verb, tmp_path):
    argv, env = nnftsmc()
    verb = [str(tmp_path / 'plot.png') if v == 'OUT' else v for v in verb]
    check(interrupt(argv + verb, dict(env, MPLBACKEND='Agg'), 2.5), verb)
