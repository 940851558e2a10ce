"""
The README's commands, as written: every line of its tested code blocks runs and succeeds.

A fenced block whose info string is ``bash test`` is run line by line as written (in a
temporary directory, after ``source setup.sh``: the venv, install/setup.bash and every
executable on PATH); ``bash test-help`` blocks hold commands too long to run here: each
``nnftsmc <verb> ...`` runs as ``nnftsmc <verb> --help`` and every ``--option`` of the
line must appear in that help, a node (``recorder --ros-args ...``) must exist as an
executable, ``make <target>`` runs as ``make -n <target>`` and ``source setup.sh`` as
written, both in the repository root (where the README runs them).  A command that does not
exist, an unknown verb or option, or a non-zero exit fails the test.
"""

import os
from pathlib import Path
import re
import shlex
import subprocess

import pytest

pytestmark = pytest.mark.processes

REPO = Path(__file__).resolve().parents[1]
README = REPO / 'README.md'
INSTALLED = REPO / 'install' / 'nnftsmc_ros' / 'lib' / 'nnftsmc_ros'
FENCE = re.compile(r'^```bash (test|test-help)\s*\n(.*?)^```\s*$', re.M | re.S)


def readme_commands():
    """Return ``[(mode, command)]`` of the README's tested blocks (continuations joined)."""
    out = []
    for mode, body in FENCE.findall(README.read_text(encoding='utf-8')):
        body = body.replace('\\\n', ' ')
        for line in body.splitlines():
            command = strip_comment(line).strip()
            if command:
                out.append((mode, command))
    return out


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


def run_in_shell(command, cwd, timeout=300):
    """Run ``command`` in bash after ``source setup.sh``; return the CompletedProcess."""
    script = f'source {shlex.quote(str(REPO / "setup.sh"))} >/dev/null\n{command}\n'
    env = dict(os.environ, MPLBACKEND='Agg')
    env.pop('PYTHONPATH', None)  # as in a fresh shell: setup.sh provides it
    return subprocess.run(['bash', '-c', script], cwd=str(cwd), env=env, capture_output=True,
                          text=True, timeout=timeout)


COMMANDS = readme_commands()


def test_readme_has_tested_blocks():
    """The Quick start and Record/replay/plot sections are tested (the fences are there)."""
    modes = {mode for mode, _ in COMMANDS}
    assert modes == {'test', 'test-help'}, COMMANDS
    assert any(c.startswith('nnftsmc bringup') for _, c in COMMANDS)
    assert any(c.startswith('nnftsmc echo') for _, c in COMMANDS)
    assert any(c.startswith('make shell') for _, c in COMMANDS)


@pytest.fixture(scope='module')
def shell_dir(tmp_path_factory):
    """Return the working directory all README commands share (bags flow between them)."""
    if not (REPO / 'install' / 'setup.bash').is_file() or not INSTALLED.is_dir():
        pytest.fail('the package is not built: colcon build first (make build)')
    return tmp_path_factory.mktemp('readme')


@pytest.mark.parametrize('mode, command', COMMANDS, ids=[c[:60] for _, c in COMMANDS])
def test_readme_command(mode, command, shell_dir):
    """One README command: it exists, and runs (or its --help lists the options it uses)."""
    if mode == 'test':
        result = run_in_shell(command, shell_dir)
        assert result.returncode == 0, (command, result.stdout[-3000:], result.stderr[-3000:])
        assert 'Traceback' not in result.stderr, (command, result.stderr[-3000:])
        return
    run, options = help_form(command)
    result = run_in_shell(run, shell_dir, timeout=120)
    assert result.returncode == 0, (command, run, result.stdout[-3000:], result.stderr[-3000:])
    for option in options:
        assert re.search(rf'(^|[\s,\[]){re.escape(option)}\b', result.stdout), \
            (command, option, result.stdout)


def test_help_form_catches_unknown_verbs_and_options(shell_dir):
    """The check itself can fail: an unknown verb exits non-zero, a missing option is seen."""
    run, _ = help_form('nnftsmc no-such-verb --x')
    assert run_in_shell(run, shell_dir, timeout=60).returncode != 0
    run, options = help_form('nnftsmc bringup --no-such-option')
    result = run_in_shell(run, shell_dir, timeout=60)
    assert result.returncode == 0 and options == ['--no-such-option']
    assert '--no-such-option' not in result.stdout
    run, _ = help_form('no_such_node --ros-args -p x:=1')
    assert run_in_shell(run, shell_dir, timeout=60).returncode != 0
