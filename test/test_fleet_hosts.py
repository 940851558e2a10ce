"""Two test hosts (trainer host + one actor host, network namespaces): learning over the LAN."""

import json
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


@pytest.mark.skipif(REASON is not None, reason=f'no network namespaces here: {REASON}')
def test_actor_host_cut_off_for_5_s_keeps_controlling(tmp_path):
    """The actor keeps its lockstep loop while cut off; the sequence numbers account exactly."""
    import sys

    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    from nnftsmc_ros.names import TRAINER_NODE
    from nnftsmc_ros.tools.fleet import (actor_params, read_monitor, start, start_actor,
                                         wait_children, wait_monitor, write_scenarios)
    from nnftsmc_ros.tools.launch import ros_args, ros_environment
    from nnftsmc_ros.tools.procs import ProcessGroup
    import numpy as np

    scenario = write_scenarios(str(tmp_path / 'scenarios'), 1, seed=2, duration=8.0)[0]
    key, mon = str(tmp_path / 'weights.key'), str(tmp_path / 'monitor.json')
    work = str(tmp_path / 'work')
    os.makedirs(work)
    lan = netns.TestLan(['trainer', 'a0'], run_id=os.getpid() + 11).up()
    env = {k: lan.env()[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                     'FASTDDS_BUILTIN_TRANSPORTS')}
    try:
        with ProcessGroup(output=None, log_dir=str(tmp_path / 'logs'),
                          sigint_timeout=5.0) as group:
            trainer = start(group, TRAINER_NODE, TRAINER_NODE, ros_args(params=[
                ('checkpoint_in', default_checkpoint_path()), ('weights_key_file', key),
                ('warm_updates', 300)]), lan.prefix('trainer'), env)
            group.start('monitor', lan.prefix('trainer') + [
                sys.executable, '-m', 'nnftsmc_ros.tools.fleet', 'monitor', '--actors', '1',
                '--out', mon], env=ros_environment(env), inherit_env=False)
            assert wait_monitor(mon, lambda s: s.get('weights_seen'), 60.0, trainer.running)
            children = start_actor(group, 0, actor_params(0, scenario, work, key_file=key),
                                   work, lan.prefix('a0'), env)

            def rows(state):
                return ((state.get('status') or {}).get('actors') or {}).get(
                    'arm0', {}).get('rows', 0)

            assert wait_monitor(mon, lambda s: rows(s) > 0, 60.0, children[1].running)
            lan.partition('a0')
            time.sleep(1.0)
            at_cut = rows(read_monitor(mon))  # what was in flight has arrived
            time.sleep(4.0)
            during = rows(read_monitor(mon))
            assert during == at_cut < 7999, 'transitions crossed a cut link'
            assert any(c.running() for c in children), 'the episode ended before the heal'
            lan.heal('a0')
            wait_children(children, 75.0, 'the cut-off actor', [trainer])
            time.sleep(2.0)
            state = read_monitor(mon)
    finally:
        lan.down()
    with np.load(os.path.join(work, 'arm0_arm_sim.npz')) as sim:
        counters = json.loads(str(sim['counters']))
    # every tick answered exactly once: it kept controlling (a state republished during a
    # stall may be answered twice; arm_sim drops that duplicate and counts it)
    assert counters['commands'] - counters['duplicates_dropped'] == 8000
    arm0 = state['status']['actors']['arm0']
    sent_rows = 7999  # one transition per tick after the first
    # exact accounting: every batch is either received or counted lost (100 rows each,
    # the last one shorter), nothing else
    assert arm0['batches'] + arm0['lost'] == arm0['last_seq'] + 1 == 80
    assert arm0['rows'] + 100 * arm0['lost'] == sent_rows
    assert arm0['sessions'] == 1
    print(f'cut-off actor: {arm0}, rows received while cut {during}')
