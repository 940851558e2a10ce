"""
Fuzzed bag files (issue 24 "Files" goal): no reader exceeds 1 GB, 30 s, or a traceback.

Runs ``bag_fuzz_child.py`` (hypothesis, a bounded number of examples) in its own process
with its address space capped, and checks the child's peak resident memory from ``wait4``.
"""

import json
import os
import sys

from hostile_bag_utils import run_measured
import pytest

pytestmark = pytest.mark.processes

CHILD = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'bag_fuzz_child.py')
EXAMPLES = 40


def test_no_bag_reader_exceeds_its_bounds_on_fuzzed_files(tmp_path):
    """Hostile folders: every example returns or refuses; peak RSS < 1 GB, CPU < 30 s each."""
    result = run_measured([sys.executable, CHILD, str(tmp_path), str(EXAMPLES)],
                          timeout=600.0, limit_bytes=3 << 30)
    assert result['rc'] == 0, (result['out'][-3000:], result['err'][-5000:])
    assert 'Traceback' not in result['err'], result['err'][-5000:]
    stats = json.loads(result['out'].strip().splitlines()[-1])
    assert stats['examples'] >= EXAMPLES
    assert stats['max_cpu'] < 30.0
    assert result['rss'] < 1_000_000_000, result['rss']
    print(f"fuzz: {stats['examples']} examples, max {stats['max_cpu']:.2f} s CPU per "
          f"example, peak RSS {result['rss'] / 1e6:.0f} MB, {result['seconds']:.0f} s")
