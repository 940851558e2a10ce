"""
Fuzzed run bags through the training path (issue 24 goal): no traceback, 1 GB, 30 s.

Runs ``bag_train_fuzz_child.py`` (hypothesis: message contents, names, values, stamps,
endianness, damaged bytes; the dataset builder for the paper arm and Panda, then one
offline update) in its own process with its address space capped, and checks the child's
peak resident memory from ``wait4``.  A few examples only: the suite is long.
"""

import json
import os
import sys

from hostile_bag_utils import run_measured
import pytest

pytestmark = pytest.mark.processes

CHILD = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'bag_train_fuzz_child.py')
EXAMPLES = 12


def test_the_training_path_stays_within_its_bounds_on_fuzzed_run_bags(tmp_path):
    """Every drawn bag gives finite rows of 12 n or a BagError; RSS < 1 GB, CPU < 30 s each."""
    result = run_measured([sys.executable, CHILD, str(tmp_path), str(EXAMPLES)],
                          timeout=900.0, limit_bytes=3 << 30)
    assert result['rc'] == 0, (result['out'][-3000:], result['err'][-5000:])
    assert 'Traceback' not in result['err'], result['err'][-5000:]
    stats = json.loads(result['out'].strip().splitlines()[-1])
    assert stats['examples'] >= EXAMPLES and stats['rows'] > 0, stats
    assert stats['max_cpu'] < 30.0
    assert result['rss'] < 1_000_000_000, result['rss']
    print(f"fuzz: {stats['examples']} examples, {stats['rows']} rows, max "
          f"{stats['max_cpu']:.2f} s CPU per example, peak RSS {result['rss'] / 1e6:.0f} MB, "
          f"{result['seconds']:.0f} s")
