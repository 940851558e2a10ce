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
    program = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ''
    is_node = (program in ('arm_sim', 'controller', 'trainer', 'recorder', 'player', '-c')
               or (program.endswith('.py') and os.sep + 'nodes' + os.sep in sys.argv[0]))
    if not is_node:
        return False
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_stop_signal)
    return True
