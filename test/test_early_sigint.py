"""
Ctrl-C in the first moments of an installed executable: a clean stop, never a traceback.

The executables of ``colcon build`` (``install/nnftsmc_ros/lib/nnftsmc_ros/<exe>``, setup.py
``SCRIPT``) start Python through ``env --block-signal=INT,TERM``, so a SIGINT during the
interpreter's start (``site``, the ``.pth`` files) or the imports is held and handed to the
program (``nnftsmc_ros.ros.stop.run_entry_point``): a node exits 0 (its convention,
``run_main``), a tool 130 with ``<tool>: interrupted`` (``cli.run_tool``).  Before that fix a
SIGINT 10-30 ms after the start gave ``Fatal Python error: init_import_site`` with a
traceback (exit 1) or a KeyboardInterrupt traceback from the script.

The one moment nothing can catch: the ~1 ms while ``env`` itself loads, before it blocks the
signals; there the kernel's default action ends the process by SIGINT, silently.  The test
reads ``/proc/<pid>/exe`` just before each signal to tell the two apart.
"""

import os
from pathlib import Path
import signal
import subprocess
import time

from nnftsmc_ros.harness.procs import stop_popens
import pytest

pytestmark = pytest.mark.processes

REPO = Path(__file__).resolve().parents[1]
EXE_DIR = REPO / 'install' / 'nnftsmc_ros' / 'lib' / 'nnftsmc_ros'
#: s after the start (Popen returned: the executable was exec'd) at which SIGINT comes.
DELAYS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)


def _sigint_at(argv, delay, cwd):
    """Start ``argv``, SIGINT it after ``delay`` s; return (program at the signal, rc, err)."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd)
    try:
        if delay:
            time.sleep(delay)
        try:
            program = os.path.basename(os.readlink(f'/proc/{proc.pid}/exe'))
        except OSError:
            program = '?'
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f'{argv[0]} still running 30 s after SIGINT at {delay} s')
    finally:
        stop_popens([proc], grace=2.0)
    return program, proc.returncode, err.decode(errors='replace')


@pytest.mark.parametrize('exe, args, code', [
    ('arm_sim', [], 0),  # a node: run_main's clean stop
    ('nnftsmc', ['benchmark', '--no-figures', '--output', 'bench'], 130),  # a tool: Ctrl-C
])
def test_sigint_while_starting_is_a_clean_stop(tmp_path, exe, args, code):
    """SIGINT at 0-0.5 s: the program's own exit code, no traceback, no fatal error."""
    path = EXE_DIR / exe
    if not path.is_file():
        pytest.skip('not built (colcon build)')
    with open(path) as script:
        assert '--block-signal=INT,TERM' in script.readline(), 'shebang without env blocking'
    reached = 0
    for delay in DELAYS:
        program, rc, err = _sigint_at([str(path)] + args, delay, str(tmp_path))
        where = (exe, delay, program, rc, err[-2000:])
        assert 'Traceback' not in err and 'Fatal Python error' not in err, where
        if program == 'env' and rc == -signal.SIGINT:
            assert err == '', where  # killed by the kernel before env blocked the signal
            continue
        reached += 1
        assert rc == code, where
        if code == 130:
            assert err.rstrip().endswith(('nnftsmc benchmark: interrupted',
                                          'nnftsmc: interrupted')), where
    # Most signals must have reached the interpreter, or the test checked nothing.
    assert reached >= len(DELAYS) - 2, reached
