"""
Named child processes with prefixed output and a robust stop, as a launch file would do.

Usage::

    with ProcessGroup() as group:            # leaving the block stops every child
        group.start('arm_sim', ['arm_sim', '--ros-args', ...], env={'ROS_DOMAIN_ID': '7'})
        group.start('controller', [...])
        child = group.wait_any(timeout=None, stop_event=stop)   # first child to exit
        codes = group.stop_all()             # {name: returncode}

Every child runs in a session (process group) of its own, so a Ctrl-C in the terminal
reaches only the parent, which then stops the children in order: SIGINT to each child's
process group, SIGTERM after ``sigint_timeout`` s, SIGKILL after ``sigterm_timeout`` s
more.  Children also get SIGTERM from the kernel if the parent dies (Linux
PR_SET_PDEATHSIG), so none outlive a SIGKILLed parent.  Each output line of a child
(stdout and stderr merged) is written to ``output`` as ``[name] line`` and kept in the
child's last ``tail_lines`` lines; with ``log_dir`` it is also written to
``<log_dir>/<name>.log``.
"""

import collections
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, List, Mapping, Optional, Sequence

__all__ = ['Child', 'ProcessGroup', 'describe_returncode', 'stop_popens']

_PR_SET_PDEATHSIG = 1
#: s; stop_all sends SIGINT only to children at least this old (see stop_all).
MIN_AGE_FOR_SIGINT = 0.5


def _die_with_parent():
    """Ask the kernel to send SIGTERM to this (child) process when its parent exits."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except Exception:  # noqa: B902 - not Linux: the parent's stop_all still applies
        pass


def describe_returncode(code: Optional[int]) -> str:
    """Return 'exit code N', 'killed by SIGX' or 'running' for a Popen returncode."""
    if code is None:
        return 'running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


def stop_popens(procs: Sequence[subprocess.Popen], grace: float = 5.0) -> None:
    """
    Stop bare Popens (not of a ProcessGroup): SIGINT, then SIGTERM, then SIGKILL.

    Each signal goes to every one still running; the next one after ``grace`` s.  Waits for
    them all.  For tests that start processes with subprocess themselves.
    """
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            break
        for p in alive:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.poll() is None for p in alive):
            time.sleep(0.02)
    for p in procs:
        p.wait()


class Child:
    """One started process: its name, command, Popen and the tail of its output."""

    def __init__(self, name: str, command: Sequence[str], popen: subprocess.Popen,
                 tail_lines: int):
        """Wrap a started Popen (use ProcessGroup.start)."""
        self.name = name
        self.command = list(command)
        self.popen = popen
        self.pid = popen.pid
        self.tail = collections.deque(maxlen=tail_lines)
        self.started = time.monotonic()
        self.stop_requested = False
        self.reader: Optional[threading.Thread] = None

    @property
    def returncode(self) -> Optional[int]:
        """Return the exit status (negative: killed by that signal), None while running."""
        return self.popen.poll()

    def running(self) -> bool:
        """Return whether the process has not exited yet."""
        return self.popen.poll() is None

    def signal(self, sig: int) -> bool:
        """Send ``sig`` to the child's process group; return False if it is gone."""
        if self.popen.poll() is not None:
            return False
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            return False
        except PermissionError:
            try:
                self.popen.send_signal(sig)
            except ProcessLookupError:
                return False
        return True

    def describe(self) -> str:
        """Return e.g. ``'arm_sim (pid 123): exit code 1'``."""
        return f'{self.name} (pid {self.pid}): {describe_returncode(self.returncode)}'


class ProcessGroup:
    """
    Start named children, forward their output with a prefix, stop them all robustly.

    ``output``: text stream for the prefixed lines (default sys.stdout; None: discard);
    ``log_dir``: also write ``<name>.log`` files there; ``sigint_timeout`` /
    ``sigterm_timeout``: seconds to wait after SIGINT / SIGTERM before escalating;
    ``tail_lines``: output lines kept per child (``Child.tail``).
    """

    def __init__(self, output=sys.stdout, log_dir: Optional[str] = None,
                 sigint_timeout: float = 5.0, sigterm_timeout: float = 3.0,
                 tail_lines: int = 20):
        """Create an empty group."""
        self.output = output
        self.log_dir = log_dir
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.tail_lines = tail_lines
        self.children: List[Child] = []
        self._lock = threading.Lock()
        self._exited = threading.Condition(self._lock)
        if log_dir:
            os.makedirs(log_dir, exist_ok=True)

    # -- starting ---------------------------------------------------------------------------

    def start(self, name: str, command: Sequence[str], env: Optional[Mapping[str, str]] = None,
              cwd: Optional[str] = None, inherit_env: bool = True) -> Child:
        """
        Start ``command`` as child ``name`` and return it.

        ``env`` is added to (``inherit_env``) or replaces the parent's environment;
        ``PYTHONUNBUFFERED=1`` is set so Python children's lines arrive at once.
        Raises ValueError for a duplicate name, OSError when the command cannot be run.
        """
        if any(c.name == name for c in self.children):
            raise ValueError(f'a child named {name!r} already exists')
        full_env = dict(os.environ) if inherit_env else {}
        full_env.update({str(k): str(v) for k, v in (env or {}).items()})
        full_env.setdefault('PYTHONUNBUFFERED', '1')
        popen = subprocess.Popen(
            list(command), env=full_env, cwd=cwd, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform.startswith('linux') else None)
        child = Child(name, command, popen, self.tail_lines)
        log = open(os.path.join(self.log_dir, f'{name}.log'), 'w', encoding='utf-8') \
            if self.log_dir else None
        child.reader = threading.Thread(target=self._pump, args=(child, log),
                                        name=f'procs-{name}', daemon=True)
        with self._lock:
            self.children.append(child)
        child.reader.start()
        return child

    def _pump(self, child: Child, log):
        """Forward the child's output lines until EOF, then note its exit."""
        prefix = f'[{child.name}] '
        try:
            for raw in iter(child.popen.stdout.readline, b''):
                line = raw.decode('utf-8', errors='replace').rstrip('\r\n')
                child.tail.append(line)
                if log is not None:
                    log.write(line + '\n')
                    log.flush()
                if self.output is not None:
                    with self._lock:
                        try:
                            self.output.write(prefix + line + '\n')
                            self.output.flush()
                        except (OSError, ValueError):
                            pass
        finally:
            child.popen.stdout.close()
            if log is not None:
                log.close()
            child.popen.wait()
            with self._lock:
                self._exited.notify_all()

    # -- watching ---------------------------------------------------------------------------

    def get(self, name: str) -> Child:
        """Return the child called ``name`` (KeyError if none)."""
        for child in self.children:
            if child.name == name:
                return child
        raise KeyError(name)

    def exited(self) -> List[Child]:
        """Return the children that have exited, in start order."""
        return [c for c in self.children if not c.running()]

    def wait_any(self, timeout: Optional[float] = None,
                 stop_event: Optional[threading.Event] = None) -> Optional[Child]:
        """
        Wait until a child exits and return it (None on timeout or when ``stop_event`` is set).

        Checks every 0.1 s, so signal handlers of the main thread run meanwhile.
        """
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            for child in self.children:
                if not child.running():
                    return child
            if stop_event is not None and stop_event.is_set():
                return None
            remaining = None if end is None else end - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            with self._lock:
                self._exited.wait(0.1 if remaining is None else min(0.1, remaining))

    def wait_all(self, timeout: Optional[float] = None) -> bool:
        """Wait until every child has exited; return whether they all did."""
        end = None if timeout is None else time.monotonic() + timeout
        while any(c.running() for c in self.children):
            if end is not None and time.monotonic() >= end:
                return False
            with self._lock:
                self._exited.wait(0.1)
        return True

    # -- stopping ---------------------------------------------------------------------------

    def stop_all(self, sigint_timeout: Optional[float] = None,
                 sigterm_timeout: Optional[float] = None) -> Dict[str, int]:
        """
        Stop every running child; return ``{name: returncode}`` of all children.

        SIGINT to every child's process group at once (reverse start order), SIGTERM to
        those still running after ``sigint_timeout`` s, SIGKILL after ``sigterm_timeout``
        s more; waits for the SIGKILLed ones too.  Safe to call again.  A child started
        less than :data:`MIN_AGE_FOR_SIGINT` s ago is given that long first (a Python
        program killed by SIGINT during its interpreter start-up dies of it).
        """
        sigint_timeout = self.sigint_timeout if sigint_timeout is None else sigint_timeout
        sigterm_timeout = self.sigterm_timeout if sigterm_timeout is None else sigterm_timeout
        # A child only just started is still in the interpreter's start-up, before any of
        # its own code could take SIGINT as a stop request (it would die of
        # KeyboardInterrupt): let it get that far first.
        running = [c for c in self.children if c.running()]
        if running and sigint_timeout > 0:
            youngest = max(c.started for c in running)
            delay = min(MIN_AGE_FOR_SIGINT, youngest + MIN_AGE_FOR_SIGINT - time.monotonic())
            if delay > 0:
                time.sleep(delay)
        for sig, wait in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                          (signal.SIGKILL, 5.0)):
            alive = [c for c in reversed(self.children) if c.running()]
            if not alive:
                break
            for child in alive:
                child.stop_requested = True
                child.signal(sig)
            self.wait_all(wait)
        for child in self.children:
            if child.running():
                # A process group leader gone while a grandchild holds the pipe is fine;
                # the leader itself being alive after SIGKILL would be a kernel matter.
                child.popen.wait(timeout=5.0)
            # Grandchildren left in the child's group: make sure they go too.
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for child in self.children:
            if child.reader is not None:
                child.reader.join(timeout=2.0)
        return {c.name: c.returncode for c in self.children}

    def __enter__(self):
        """Return the group."""
        return self

    def __exit__(self, *exc):
        """Stop every child."""
        self.stop_all()
        return False
