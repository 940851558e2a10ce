"""Two test hosts (trainer host + one actor host, network namespaces): learning over the LAN."""

import os
import time

from fleet_lan_utils import lan_run_id
from nnftsmc_ros.harness import netns
from nnftsmc_ros.tools.fleet import run_fleet
import pytest

pytestmark = pytest.mark.network

REASON = netns.available()


@pytest.mark.skipif(REASON is not None, reason=f'no network namespaces here: {REASON}')
def test_trainer_host_and_actor_host(tmp_path):
    """Transitions reach the trainer host with 0 lost; the actor runs its signed weights."""
    start = time.monotonic()
    lan_id = lan_run_id(1)
    report = run_fleet(1, 1, str(tmp_path / 'run'), seed=1, duration=1.0, hosts=True,
                       timeout=60.0, say=lambda text: None, lan_id=lan_id)
    assert time.monotonic() - start < 90.0
    actor = report['per_actor']['arm0']
    assert actor['rows'] == 999 and actor['lost'] == 0 and actor['sessions'] == 1
    assert report['lost_batches'] == 0
    versions = report['versions_seen']['arm0']
    assert versions and min(versions) > 0  # the controller ran authenticated trainer weights
    assert os.path.isfile(tmp_path / 'run' / 'report.md')
    # everything made for the run is gone again
    assert f'nb{lan_id % 60000:x}' not in os.popen('ip -br link').read()


@pytest.mark.skipif(REASON is not None, reason=f'no network namespaces here: {REASON}')
def test_actor_host_cut_off_for_5_s_keeps_controlling(tmp_path):
    """The actor keeps its lockstep loop while cut off; the sequence numbers account exactly."""
    from fleet_lan_utils import LanFleet
    from nnftsmc_ros.tools.fleet import wait_children, write_scenarios

    scenario = write_scenarios(str(tmp_path / 'scenarios'), 1, seed=2, duration=8.0)[0]
    with LanFleet(tmp_path, ['a0'], run_id=lan_run_id(2)) as fleet:
        children = fleet.start_actor(0, scenario)
        assert fleet.wait(lambda s: fleet.rows(0, s) > 0, 60.0, 0)
        fleet.lan.partition('a0')
        time.sleep(1.0)
        at_cut = fleet.rows(0)  # what was in flight has arrived
        time.sleep(4.0)
        during = fleet.rows(0)
        assert during == at_cut < 7999, 'transitions crossed a cut link'
        assert any(c.running() for c in children), 'the episode ended before the heal'
        fleet.lan.heal('a0')
        wait_children(children, 75.0, 'the cut-off actor', [fleet.trainer])
        state = fleet.settle({0: (0,)})
    counters, _ = fleet.sim_record(0)
    # every tick answered exactly once: it kept controlling (a state republished during a
    # stall may be answered twice; arm_sim drops that duplicate and counts it)
    assert counters['commands'] - counters['duplicates_dropped'] == 8000
    arm0 = fleet.actor_status(0, state)
    sent_rows = 7999  # one transition per tick after the first
    # exact accounting: every batch is either received or counted lost (100 rows each,
    # the last one shorter), nothing else
    assert arm0['batches'] + arm0['lost'] == arm0['last_seq'] + 1 == 80
    assert arm0['rows'] + 100 * arm0['lost'] == sent_rows
    assert arm0['sessions'] == 1
    print(f'cut-off actor: {arm0}, rows received while cut {during}')
