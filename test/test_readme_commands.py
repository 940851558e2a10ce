"""
The README's commands, as written: every line of its tested code blocks runs and succeeds.

A fenced block whose info string is ``bash test`` runs as one bash script, as a user types
it into one shell (in a temporary directory shared by all blocks, after ``source setup.sh``:
the venv, install/setup.bash and every executable on PATH): each line as written, in order,
so a line ending in ``&`` starts a background job that later lines (``kill %1 && wait``)
use.  A foreground line that exits non-zero fails the block, naming the line; so does a
traceback on stderr, or a background job still running when the block ends.  Every block of
the "A five-minute tour" section is such a block, and the tour covers the journeys of issue
25 (run, watch, record, replay, change a gain, train, use the result).

``bash test-help`` blocks hold commands too long to run here: each ``nnftsmc <verb> ...``
runs as ``nnftsmc <verb> --help`` and every ``--option`` of the line must appear in that
help, a node (``recorder --ros-args ...``) must exist as an executable, ``make <target>``
runs as ``make -n <target>`` and ``source setup.sh`` as written, both in the repository root
(where the README runs them).  A command that does not exist, an unknown verb or option, or
a non-zero exit fails the test.
"""

import functools
import os
from pathlib import Path
import re
import shlex
import signal
import subprocess

import pytest

pytestmark = pytest.mark.processes

REPO = Path(__file__).resolve().parents[1]
README = REPO / 'README.md'
INSTALLED = REPO / 'install' / 'nnftsmc_ros' / 'lib' / 'nnftsmc_ros'
FENCE = re.compile(r'^```([^\n]*)\n(.*?)^```\s*$', re.M | re.S)
TOUR = 'A five-minute tour'
#: A block's time limit, s (the tour's training step is the longest: ~1 min on a loaded
#: machine); its lines run one after the other within it.
BLOCK_TIMEOUT = 1200


def readme_blocks(text=None):
    """Return ``[(section, info, [command, ...])]`` of every fenced block (lines joined)."""
    text = README.read_text(encoding='utf-8') if text is None else text
    blocks = []
    for match in FENCE.finditer(text):
        headings = re.findall(r'^## (.+)$', text[:match.start()], re.M)
        body = match.group(2).replace('\\\n', ' ')
        commands = [c for c in (strip_comment(line).strip() for line in body.splitlines()) if c]
        blocks.append((headings[-1] if headings else '', match.group(1).strip(), commands))
    return blocks


def strip_comment(line):
    """Return ``line`` without a ``# comment`` (the README's commands quote no ``#``)."""
    return re.sub(r'(^|\s)#.*$', '', line)


def help_form(command):
    """Return (command to run, options the help must list) for a ``test-help`` line."""
    words = shlex.split(command)
    if words[0] == 'make':  # from the repository root, as the README says
        return (f'cd {shlex.quote(str(REPO))} && make -n '
                + ' '.join(shlex.quote(w) for w in words[1:])), []
    if words[0] in ('source', '.'):
        return f'cd {shlex.quote(str(REPO))} && {command}', []
    if words[0] == 'nnftsmc':
        n = 3 if len(words) > 2 and words[1] == 'bag' and not words[2].startswith('-') else 2
        verb = words[1:n] if len(words) > 1 and not words[1].startswith('-') else []
        options = sorted({w.split('=')[0] for w in words if w.startswith('--')} - {'--help'})
        return ' '.join(['nnftsmc'] + verb + ['--help']), options
    # A node with --ros-args: it must be an installed executable.
    return f'test -x "$(command -v {shlex.quote(words[0])})"', []


def block_script(commands):
    """
    Return the bash script of a ``bash test`` block: its lines as written, each checked.

    A foreground line that exits non-zero ends the script with exit 1 and the line on
    stderr; a line ending in ``&`` is a background job; a job still running at the end fails
    the block.  Jobs left behind by a failure are sent SIGTERM when the script exits.
    """
    lines = ["trap 'kill $(jobs -p) 2>/dev/null' EXIT"]
    for command in commands:
        lines.append(command)
        if not command.endswith('&') or command.endswith('&&'):
            lines.append(f'rc=$?; if [ $rc -ne 0 ]; then echo "README line failed (exit $rc): "'
                         f'{shlex.quote(command)} >&2; exit 1; fi')
    lines.append('if [ -n "$(jobs -rp)" ]; then echo "README block left a job running: '
                 '$(jobs -r)" >&2; exit 1; fi')
    return '\n'.join(lines)


def run_in_shell(command, cwd, timeout=300):
    """Run ``command`` in bash after ``source setup.sh``; return (returncode, stdout, stderr)."""
    script = f'source {shlex.quote(str(REPO / "setup.sh"))} >/dev/null\n{command}\n'
    env = dict(os.environ, MPLBACKEND='Agg')
    env.pop('PYTHONPATH', None)  # as in a fresh shell: setup.sh provides it
    proc = subprocess.Popen(['bash', '-c', script], cwd=str(cwd), env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)  # the shell and every job it started
        try:
            out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
        pytest.fail(f'timed out after {timeout} s: {command}\n{out[-2000:]}\n{err[-2000:]}')
    return proc.returncode, out, err


BLOCKS = readme_blocks()
RUN_BLOCKS = [(section, commands) for section, info, commands in BLOCKS if info == 'bash test']
HELP_COMMANDS = [c for _, info, commands in BLOCKS if info == 'bash test-help' for c in commands]


def test_readme_has_tested_blocks():
    """The README has run and help blocks; bringup, echo and make shell are among them."""
    assert RUN_BLOCKS and HELP_COMMANDS, BLOCKS
    commands = [c for _, block in RUN_BLOCKS for c in block] + HELP_COMMANDS
    assert any(c.startswith('nnftsmc bringup') for c in commands)
    assert any(c.startswith('nnftsmc echo') for c in commands)
    assert any(c.startswith('make shell') for c in commands)


def test_the_tour_is_run_as_written():
    """Every block of the tour is a ``bash test`` block, and the tour covers the journeys."""
    tour = [(info, commands) for section, info, commands in BLOCKS if section == TOUR]
    assert len(tour) >= 5, tour
    untested = [(info, commands) for info, commands in tour if info != 'bash test']
    assert not untested, f'tour blocks that the test does not run as written: {untested}'
    commands = [c for _, block in tour for c in block]
    journeys = {
        'run the graph': r'^nnftsmc bringup\b',
        'watch live (graph in the background)': r'^nnftsmc bringup\b.*&$',
        'echo a live topic': r'^nnftsmc echo /(?!.*--bag)',
        'plot live': r'^nnftsmc plot /',
        'record': r'^nnftsmc bringup\b.*--record',
        'read the bag': r'^nnftsmc (bag info|echo .*--bag|plot --bag)',
        'replay': r'^player --ros-args -p bag:=',
        'change a gain': r'--param controller:\w+\.\w+:=',
        'train': r'^nnftsmc train\b',
        'use the result': r'--checkpoint runs/',
        'list topics and their rate': r'^nnftsmc topic (list|hz)\b',
        'set a parameter at run time': r'^nnftsmc param set /controller ',
        'use your arm': r'--scenario (panda|ur5)_default',
        'send a trajectory': r'^nnftsmc send .*--wait',
        'see it in 3D': r'^nnftsmc bringup\b.*--foxglove',
    }
    missing = [name for name, pattern in journeys.items()
               if not any(re.search(pattern, c) for c in commands)]
    assert not missing, (missing, commands)


def test_block_runner_catches_failures(tmp_path):
    """The block check itself can fail: a failing line, a traceback, a job left running."""
    code, _, err = run_in_shell(block_script(['true', 'false', 'true']), tmp_path, 60)
    assert code == 1 and 'README line failed (exit 1): false' in err, err
    code, _, err = run_in_shell(block_script(['sleep 60 &', 'true']), tmp_path, 60)
    assert code == 1 and 'left a job running' in err, err
    code, _, err = run_in_shell(block_script(['sleep 60 &', 'kill %1 && wait', 'true']),
                                tmp_path, 60)
    assert code == 0, err
    code, _, err = run_in_shell(block_script(['nnftsmc bringup --no-such-option']),
                                tmp_path, 60)
    assert code == 1 and 'nnftsmc bringup --no-such-option' in err, err


def test_readme_blocks_parse_as_written():
    """Sections, info strings and continuations are read as the README has them."""
    text = ('## A\n```bash test\nx --a \\\n  --b   # note\ny &\n```\n## B\n'
            '```bash test-help\nz\n```\n```yaml\nk: 1\n```\n')
    assert readme_blocks(text) == [('A', 'bash test', ['x --a    --b', 'y &']),
                                   ('B', 'bash test-help', ['z']), ('B', 'yaml', ['k: 1'])]


@pytest.fixture(scope='module')
def shell_dir(tmp_path_factory):
    """Return the working directory all README commands share (files flow between them)."""
    if not (REPO / 'install' / 'setup.bash').is_file() or not INSTALLED.is_dir():
        pytest.fail('the package is not built: colcon build first (make build)')
    return tmp_path_factory.mktemp('readme')


@pytest.mark.parametrize('section, commands', RUN_BLOCKS,
                         ids=[f'{s[:20]}: {c[0][:50]}' for s, c in RUN_BLOCKS])
def test_readme_block(section, commands, shell_dir):
    """One ``bash test`` block, run as one shell runs it: every line succeeds."""
    code, out, err = run_in_shell(block_script(commands), shell_dir, BLOCK_TIMEOUT)
    assert code == 0, (section, commands, out[-3000:], err[-3000:])
    assert 'Traceback' not in err, (section, commands, err[-3000:])


@functools.lru_cache(maxsize=None)
def help_output(run, cwd):
    """
    Return ``run_in_shell(run, cwd)`` of a help form, run once per distinct form.

    A verb's help does not depend on the README line: its four ``nnftsmc train`` lines (each
    ``--help`` imports torch, about 4 s of CPU) read one run.
    """
    return run_in_shell(run, cwd, timeout=120)


@pytest.mark.parametrize('command', HELP_COMMANDS, ids=[c[:60] for c in HELP_COMMANDS])
def test_readme_help_command(command, shell_dir):
    """One ``bash test-help`` command: it exists, and its --help lists the options it uses."""
    run, options = help_form(command)
    code, out, err = help_output(run, shell_dir)
    assert code == 0, (command, run, out[-3000:], err[-3000:])
    for option in options:
        assert re.search(rf'(^|[\s,\[]){re.escape(option)}\b', out), (command, option, out)


def test_help_form_catches_unknown_verbs_and_options(shell_dir):
    """The check itself can fail: an unknown verb exits non-zero, a missing option is seen."""
    run, _ = help_form('nnftsmc no-such-verb --x')
    assert run_in_shell(run, shell_dir, timeout=60)[0] != 0
    run, options = help_form('nnftsmc bringup --no-such-option')
    code, out, _ = run_in_shell(run, shell_dir, timeout=60)
    assert code == 0 and options == ['--no-such-option']
    assert '--no-such-option' not in out
    run, _ = help_form('no_such_node --ros-args -p x:=1')
    assert run_in_shell(run, shell_dir, timeout=60)[0] != 0
