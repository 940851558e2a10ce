"""
Short texts for log lines (no rclpy): what changed in a counters dict, a file's short digest.

A node's counters (e.g. arm_sim's 15 of :data:`nnftsmc_ros.arm.sim_loop.COUNTERS`) are mostly
zero on a healthy run; a log line names only those that changed (:func:`changed_counters`),
so that it stays one short line.  A checkpoint is named in logs by its path and the first 12
hex digits of its SHA-256 (:func:`file_digest`), enough to tell two files apart.
"""

import hashlib
from typing import Mapping, Optional

__all__ = ['changed_counters', 'CountersSaid', 'describe_checkpoint', 'file_digest',
           'UNTRAINED_MARK']

#: The ``custom_data`` value (prefix) that marks a bag as run with untrained actors.
UNTRAINED_MARK = 'untrained'


def changed_counters(counters: Mapping[str, int],
                     previous: Optional[Mapping[str, int]] = None) -> str:
    """
    Return ``name=value, ...`` of the counters that differ from ``previous`` (default: 0).

    In the counters' own order; 'none' when nothing changed.  With ``previous``, each entry
    also gives the change (``clamped=31 (+2)``).
    """
    parts = []
    for name, value in counters.items():
        before = (previous or {}).get(name, 0)
        if value != before:
            parts.append(f'{name}={value}' + (f' ({value - before:+})' if previous else ''))
    return ', '.join(parts) or 'none'


class CountersSaid:
    """The counters a node's log lines last named; each call says what changed since."""

    def __init__(self):
        """Nothing said yet (the first line names the non-zero counters)."""
        self.said: Optional[Mapping[str, int]] = None

    def __call__(self, counters: Mapping[str, int]) -> str:
        """Return :func:`changed_counters` since the last call, and remember ``counters``."""
        text = changed_counters(counters, self.said)
        self.said = dict(counters)
        return text


def file_digest(path: str, digits: int = 12) -> str:
    """Return the first ``digits`` hex digits of the SHA-256 of the file ``path``."""
    digest = hashlib.sha256()
    with open(path, 'rb') as handle:
        for block in iter(lambda: handle.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()[:digits]


def describe_checkpoint(path: str) -> str:
    """Return ``<path> (sha256 <12 hex digits>)``, or ``<path> (unreadable: ...)``."""
    try:
        return f'{path} (sha256 {file_digest(path)})'
    except OSError as err:
        return f'{path} (unreadable: {err.strerror or err})'
