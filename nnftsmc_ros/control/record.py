"""
The controller's record of one episode: one row per tick k, bounded, written as npz (no rclpy).

Columns (:data:`COLUMNS`): q_d (rad), dq_d (rad/s), s (the law's), tau (N m, the torque
sent), compute_ns (law.compute wall time, ns) and sent (time.monotonic() just after the
command was published, s).  A tick never answered stays NaN.  ``harness/ros_runner.py`` merges
it with arm_sim's record by tick.

The capacity is fixed when the record is made (the run's last admissible tick + 1, see
:func:`nnftsmc_ros.control.state_check.max_tick`); rows are allocated as the ticks come
(at first the run's length, at most :data:`INITIAL_ROWS`), so memory follows the ticks
actually answered, never a stamp.
"""

import json
import os
import struct

import numpy as np


def columns(n):
    """Return the column names of the record of an arm of n joints (4 n + 2)."""
    per = [tuple(f'{block}{j}' for j in range(1, n + 1)) for block in ('qd', 'dqd', 's', 'tau')]
    return sum(per, ()) + ('compute_ns', 'sent')


#: The paper arm's columns.
COLUMNS = columns(2)
#: Rows allocated up front at most (10 s at 1 kHz takes 10,001).
INITIAL_ROWS = 1 << 20


class EpisodeRecord:
    """Rows by tick index, at most ``capacity`` of them."""

    def __init__(self, capacity, initial=None, joints=2):
        """Allocate ``initial`` rows (default min(capacity, INITIAL_ROWS)), all NaN."""
        self.capacity = int(capacity)
        self.columns = columns(joints)
        n = min(self.capacity, INITIAL_ROWS) if initial is None else int(initial)
        self._rows = np.full((max(1, n), len(self.columns)), np.nan)
        # A row's floats packed into its bytes (C order, float64): a third of rows[k] = row.
        self._pack = struct.Struct(f'{len(self.columns)}d').pack_into
        self.n = 0

    def put(self, k, row):
        """Store ``row`` (len(columns) values) at tick k (0 <= k < capacity)."""
        if not 0 <= k < self.capacity:
            raise IndexError(f'tick {k} outside the record (0..{self.capacity - 1})')
        if k >= len(self._rows):
            grown = np.full((min(self.capacity, max(2 * len(self._rows), k + 1)),
                             len(self.columns)), np.nan)
            grown[:len(self._rows)] = self._rows
            self._rows = grown
        rows = self._rows
        try:
            self._pack(rows, k * rows.strides[0], *row)
        except struct.error as exc:
            raise ValueError(f'tick {k}: a row of {len(self.columns)} floats expected, got '
                             f'{len(row)} values ({exc})') from None
        if k + 1 > self.n:
            self.n = k + 1

    def mark_sent(self, k, sent):
        """Set the send time (s, time.monotonic) of tick k, if it was recorded."""
        if 0 <= k < self.n:
            self._rows[k, -1] = sent  # the last column, ``sent``

    def truncate(self, n):
        """Forget the rows from tick n on."""
        n = max(0, int(n))
        if n < self.n:
            self._rows[n:self.n] = np.nan
            self.n = n

    def clear(self):
        """Forget every row (a new episode)."""
        self._rows[:self.n] = np.nan
        self.n = 0

    def rows(self):
        """Return the rows of ticks 0..n-1 (a view)."""
        return self._rows[:self.n]

    def write(self, path, dt, law, counters):
        """Write rows, dt, law name and counters (JSON) to ``path`` (npz, atomically)."""
        tmp = path + '.tmp.npz'
        np.savez(tmp, rows=self.rows(), dt=dt, law=law, counters=json.dumps(counters))
        os.replace(tmp, path)
