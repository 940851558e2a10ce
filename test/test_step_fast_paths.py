"""The tick's cheaper checks (session 15) give what the checks they replace gave."""

from collections import deque
from itertools import repeat
import math
import operator

from nnftsmc_ros.arm.limits import within
from nnftsmc_ros.control.loop_delay import LoopDelay
from nnftsmc_ros.control.record import EpisodeRecord
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def old_within(values, bound):
    """``within`` before session 15 (the map form)."""
    return all(map(operator.le, map(abs, values), repeat(bound)))


def test_within_equals_the_map_form():
    """NaN, infinities, signed zeros, empty and a NaN bound: the same verdict."""
    rng = np.random.default_rng(3)
    specials = [math.nan, math.inf, -math.inf, -0.0, 0.0, 1e4, -1e4, 1e4 + 1e-9]
    cases = [(), (math.nan,)]
    for _ in range(400):
        n = int(rng.integers(1, 8))
        values = list(rng.normal(0.0, 8e3, n))
        for j in range(n):
            if rng.random() < 0.2:
                values[j] = specials[int(rng.integers(len(specials)))]
        cases.append(tuple(values))
    verdicts = set()
    for values in cases:
        for bound in (1e4, math.inf, math.nan, 0.0):
            assert within(values, bound) is old_within(values, bound), (values, bound)
            verdicts.add(within(values, bound))
    assert verdicts == {True, False}


def reference_delays(events, limit, recover, window, history):
    """Return the loop delays and degraded flags as before session 15 (a sorted median)."""
    sent, recent, degraded, out = deque(maxlen=history), deque(maxlen=window), False, []
    for kind, k, tau in events:
        if kind == 'sent':
            sent.append((k, tuple(tau)))
            continue
        if not sent:
            out.append((None, degraded))
            continue
        delay = history
        for j, c in reversed(sent):
            if j < k and all(a == b or (b != 0.0 and (a > 0.0) == (b > 0.0) and abs(a) > abs(b))
                             for a, b in zip(c, tau)):
                delay = k - 1 - j
                break
        recent.append(delay)
        if limit > 0.0 and len(recent) == window:
            median = float(np.median(recent))
            if not degraded and median >= limit:
                degraded = True
            elif degraded and median <= recover:
                degraded = False
        out.append((delay, degraded))
    return out


def loop_events(seed, ticks=600):
    """Lockstep stretches (delay 0), clamps, late stretches and unknown torques."""
    rng = np.random.default_rng(seed)
    events, late = [], 0
    for k in range(ticks):
        tau = tuple(float(v) for v in rng.normal(0.0, 50.0, 7))
        events.append(('sent', k, tau))
        if k % 97 == 0:
            late = int(rng.integers(0, 5))  # a stretch of this many periods late
        roll = rng.random()
        if roll < 0.05:
            applied = tuple(float(v) for v in rng.normal(0.0, 50.0, 7))  # unknown
        else:
            src = [e for e in events if e[0] == 'sent' and e[1] <= max(0, k - late)][-1][2]
            applied = tuple(min(max(v, -30.0), 30.0) if roll < 0.3 else v for v in src)
        events.append(('state', k + 1, applied))
    return events


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_observe_finite_and_the_median_shortcut_match_the_sorted_median(seed):
    """observe_finite = observe = the sorted median's delays and degraded flags, per tick."""
    limit, recover, window, history = 2.0, 0.0, 20, 16
    events = loop_events(seed)
    expected = reference_delays(events, limit, recover, window, history)
    for method in ('observe', 'observe_finite'):
        loop = LoopDelay(limit=limit, recover=recover, window=window, history=history)
        got = []
        for kind, k, tau in events:
            if kind == 'sent':
                loop.sent(k, tau)
            else:
                got.append((getattr(loop, method)(k, tau), loop.degraded))
        assert got == expected, method
    flags = [d for _, d in expected]
    assert True in flags and False in flags  # both states reached: the check can fail
    assert {d for d, _ in expected} >= {0, 1, history}


def test_record_rows_equal_numpy_assignment():
    """A row put is packed as rows[k] = row stores it (NaN, -0.0, ints); a bad one refused."""
    record = EpisodeRecord(50, initial=2, joints=3)
    expected = np.full((50, len(record.columns)), np.nan)
    rng = np.random.default_rng(5)
    for k in (0, 1, 7, 3, 49):
        row = (*rng.normal(size=len(record.columns) - 3), -0.0, 123456789, np.nan)
        record.put(k, row)
        expected[k] = row
    rows = record.rows()
    assert rows.shape == (50, len(record.columns))
    assert rows.tobytes() == expected.tobytes()
    with pytest.raises(ValueError, match='a row of 14 floats expected, got 3'):
        record.put(4, (1.0, 2.0, 3.0))
    with pytest.raises(IndexError):
        record.put(50, expected[0])
