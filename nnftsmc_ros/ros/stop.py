"""
Stop requests of node processes: SIGINT / SIGTERM set a flag instead of raising.

Imported first of all by :mod:`nnftsmc_ros.nodes` (its ``__init__``), so a Ctrl-C that comes
while a node program is still importing rclpy, numpy or torch (seconds under load) makes it
exit 0 once :func:`nnftsmc_ros.ros.runtime.run_main` runs, not die by SIGINT halfway.  The
installed executables (setup.py ``SCRIPT``) hold the signals from the first moment of the
interpreter on and end in :func:`run_entry_point`.
"""

import importlib
import os
import signal
import sys
import threading

#: Signals (SIGINT, SIGTERM) that asked this node process to stop; see :func:`run_main`.
STOP_SIGNALS = []
_STOP = threading.Event()


def _on_stop_signal(signum, _frame):
    STOP_SIGNALS.append(signum)
    _STOP.set()


#: The node programs (console scripts) of the package.
NODE_PROGRAMS = ('arm_sim', 'controller', 'trainer', 'recorder', 'player', 'composed',
                 'foxglove_bridge')


def is_node_program() -> bool:
    """
    Tell whether this process is a node program of the package.

    An installed executable (``lib/nnftsmc_ros/<node>``), ``python -m nnftsmc_ros.nodes.<node>``
    (while the package imports, ``sys.argv[0]`` is still ``-m``: ``sys.orig_argv`` says which
    module runs), a node file run as a script, or bringup's ``python -c``.
    """
    argv0 = sys.argv[0] if sys.argv and sys.argv[0] else ''
    program = os.path.basename(argv0)
    if program in NODE_PROGRAMS + ('-c',):
        return True
    if program.endswith('.py') and os.sep + 'nodes' + os.sep in argv0:
        return True
    orig = list(getattr(sys, 'orig_argv', []))
    if '-m' in orig:
        index = orig.index('-m')
        return index + 1 < len(orig) and orig[index + 1].startswith('nnftsmc_ros.nodes.')
    return False


def defer_stop_signals():
    """
    Turn SIGINT / SIGTERM into a stop request instead of KeyboardInterrupt / death.

    Installed as soon as this module is imported by a node program (before rclpy and numpy
    load, which takes seconds under load), so a Ctrl-C that comes while the node is still
    starting makes it exit 0 once :func:`run_main` runs, not die by SIGINT halfway through
    an import.  Only in the main thread of a node program (an executable of this package,
    ``python -m nnftsmc_ros.nodes.<node>`` or bringup's ``python -c``), never inside a test
    process that imports the module.
    """
    if threading.current_thread() is not threading.main_thread():
        return False
    if not is_node_program():
        return False
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_stop_signal)
    return True


def run_entry_point(module, function, held=(), holder=None):
    """
    Import and call ``module:function``, an installed executable's entry point; its code.

    The executable (setup.py ``SCRIPT``) starts Python with SIGINT / SIGTERM blocked (``env
    --block-signal`` in its shebang), installs ``holder``, which appends each signal to
    ``held``, and unblocks them: a Ctrl-C at any moment of the interpreter's start or of the
    imports is kept, never raised in the middle of an import.  Once ``module`` is imported,
    a node program (whose import installed :func:`defer_stop_signals`) gets the held signals
    as stop requests: :func:`~nnftsmc_ros.ros.runtime.run_main` then says it was stopped
    before it started and exits 0.  A tool gets SIGINT / SIGTERM back as Python has them
    (KeyboardInterrupt; termination); a held SIGINT ends it as Ctrl-C ends a tool
    (``<prog>: interrupted``, exit 130, :func:`nnftsmc_ros.tools.cli.run_tool`), a held
    SIGTERM by SIGTERM.  A KeyboardInterrupt out of the entry point ends it the same way.
    Returns the exit code.
    """
    prog = os.path.basename(sys.argv[0] if sys.argv and sys.argv[0] else module)
    try:
        entry = getattr(importlib.import_module(module), function)
    except KeyboardInterrupt:  # a holder replaced by a default handler during the import
        return _interrupted(prog)
    defaults = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
    node = signal.getsignal(signal.SIGINT) is _on_stop_signal
    for sig, default in defaults.items():
        if holder is not None and signal.getsignal(sig) is holder:
            signal.signal(sig, default)
    if held and node:
        for signum in list(held):
            _on_stop_signal(signum, None)
    elif held:
        if signal.SIGINT not in held:  # SIGTERM: the death it would have been
            os.kill(os.getpid(), signal.SIGTERM)
        return _interrupted(prog)
    try:
        return entry()
    except KeyboardInterrupt:
        return _interrupted(prog)


def _interrupted(prog):
    sys.stderr.write(f'{prog}: interrupted\n')
    return 130
