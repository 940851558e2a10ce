"""Two test hosts (trainer host + one actor host, network namespaces): learning over the LAN."""

import os
import time

from nnftsmc_ros.tools import netns
from nnftsmc_ros.tools.fleet import run_fleet
import pytest

pytestmark = pytest.mark.network

REASON = netns.available()


@pytest.mark.skipif(REASON is not None, reason=f'no network namespaces here: {REASON}')
def test_trainer_host_and_actor_host(tmp_path):
    """Transitions reach the trainer host with 0 lost; the actor runs its signed weights."""
    start = time.monotonic()
    report = run_fleet(1, 1, str(tmp_path / 'run'), seed=1, duration=1.0, hosts=True,
                       timeout=60.0, say=lambda text: None, lan_id=os.getpid() + 7)
    assert time.monotonic() - start < 90.0
    actor = report['per_actor']['arm0']
    assert actor['rows'] == 999 and actor['lost'] == 0 and actor['sessions'] == 1
    assert report['lost_batches'] == 0
    versions = report['versions_seen']['arm0']
    assert versions and min(versions) > 0  # the controller ran authenticated trainer weights
    assert os.path.isfile(tmp_path / 'run' / 'report.md')
    # everything made for the run is gone again
    assert f'nb{(os.getpid() + 7) % 60000:x}' not in os.popen('ip -br link').read()
