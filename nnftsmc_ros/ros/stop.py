"""
Stop requests of node processes: SIGINT / SIGTERM set a flag instead of raising.

Imported first of all by :mod:`nnftsmc_ros.nodes` (its ``__init__``), so a Ctrl-C that comes
while a node program is still importing rclpy, numpy or torch (seconds under load) makes it
exit 0 once :func:`nnftsmc_ros.ros.runtime.run_main` runs, not die by SIGINT halfway.
"""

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
