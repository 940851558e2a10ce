"""Helpers shared by the recorder and player tests (DDS isolation, processes, publishing)."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

# Keep every DDS participant of this test run to itself (see ../shared/notes/ros_on_pypi.md).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

from nnftsmc_ros.harness.launch import ros_environment  # noqa: E402 - after the environment
from nnftsmc_ros.tools.bag_benchmark import sleep_until  # noqa: E402 - after the environment
from ros_graph_test_utils import Ros  # noqa: E402 - after the environment above

REPO = Path(__file__).resolve().parents[1]


def child_env():
    """Return the environment for a child ROS process: same domain, package importable."""
    env = ros_environment({'PYTHONPATH': str(REPO)})
    env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
    return env


class RosHarness(Ros):
    """A private rclpy Context with an executor spinning in a background thread."""

    def __init__(self):
        """Init the context and start spinning."""
        super().__init__()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: B902 - the context was shut down under the executor
            pass

    def close(self):
        """Stop spinning, destroy the nodes (in reverse order) and shut the context down."""
        super().close()
        self._thread.join(timeout=2.0)


def wait_for(predicate, timeout, period=0.02):
    """Poll ``predicate`` until true or ``timeout`` s; return its last value."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(period)
        value = predicate()
    return value


#: The node executables of ``colcon build`` (setup.py ``SCRIPT``), as a user starts them.
EXE_DIR = REPO / 'install' / 'nnftsmc_ros' / 'lib' / 'nnftsmc_ros'


def start_node_process(module, params, log_path, installed=False):
    """
    Start ``python -m module --ros-args -p k:=v ...`` with stdout/stderr into log_path.

    ``installed``: start the built executable of ``module``'s last name instead
    (``install/.../lib/nnftsmc_ros/<node>``), which holds SIGINT / SIGTERM from the
    interpreter's first instruction on (``python -m`` is exposed to them until the package's
    ``nodes/__init__`` runs).
    """
    if installed:
        exe = EXE_DIR / module.rpartition('.')[2]
        assert exe.is_file(), f'{exe} not built (colcon build)'
        args = [str(exe), '--ros-args']
    else:
        args = [sys.executable, '-m', module, '--ros-args']
    for key, value in params.items():
        args += ['-p', f'{key}:={value}']
    log = open(log_path, 'wb')
    return subprocess.Popen(args, env=child_env(), stdout=log, stderr=subprocess.STDOUT,
                            cwd=str(REPO)), log


def run_node_to_exit(module, params, log_path, timeout=30.0):
    """Run a node process until it exits by itself (SIGKILL after ``timeout`` s); (code, log)."""
    proc, log = start_node_process(module, params, log_path)
    try:
        proc.wait(timeout=timeout)
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
    return proc.returncode, Path(log_path).read_text()


def stop_process(proc, sig=signal.SIGINT, timeout=10.0):
    """Send ``sig`` and wait; SIGKILL if it does not end in ``timeout`` s; return the code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)
    return proc.returncode


def publish_at_rate(publisher, payloads, rate_hz):
    """
    Publish every element of ``payloads`` at ``rate_hz`` (absolute schedule).

    Returns (published count, achieved rate in Hz).
    """
    period = 1.0 / rate_hz
    start = time.perf_counter()
    count = 0
    for k, payload in enumerate(payloads):
        sleep_until(start + k * period)
        publisher.publish(payload)
        count += 1
    elapsed = time.perf_counter() - start
    return count, (count - 1) / elapsed if elapsed > 0 else float('inf')
