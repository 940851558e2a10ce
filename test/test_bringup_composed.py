"""``bringup --composed``: the loop in one process with the episode report (was a KeyError)."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.processes

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def test_bringup_composed_reports_its_episodes(tmp_path):
    from ros_graph_test_utils import write_scenario
    path = write_scenario(tmp_path / 'short.yaml', duration=0.5)  # 500 ticks
    env = dict(os.environ, PYTHONUNBUFFERED='1',
               PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'nnftsmc_ros.tools.bringup', '--composed', '--law', 'nnftsmc',
         '--scenario', path, '--loop', '--episodes', '2'], env=env, cwd=str(tmp_path),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out  # before: "error: KeyError: 'controller'", exit 1
    assert '[bringup] started composed' in out, out
    lines = [x for x in out.splitlines() if x.startswith('[bringup] episode ')
             and ' done: ' in x]
    assert len(lines) == 2 and all('E_s = ' in x for x in lines), out
    assert '2 episodes done (--episodes): stopping' in out
