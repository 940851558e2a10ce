"""
Fleet faults over a netns LAN: the trainer host cut off for 5 s; 10 % loss on every link.

Hosts: ``trainer`` (trainer + monitor) and one per actor (``arm_sim`` + ``controller`` of
``/armk``, its loop on that host); see ``fleet_lan_utils.LanFleet`` and doc/fleet.md,
*Faults measured*.
"""

import os
import time

from fleet_lan_utils import lan_run_id, LanFleet
from nnftsmc_ros.harness import netns
from nnftsmc_ros.tools.fleet import wait_children, write_scenarios
import numpy as np
import pytest

pytestmark = pytest.mark.network

REASON = netns.available()
LOSS_REASON = REASON or netns.loss_available()
#: arm_sim's default real-time watchdog timeout, s (``watchdog_timeout``, sim_params).
WATCHDOG_TIMEOUT = 0.05
#: A real-time actor as deployed: SCHED_FIFO for arm_sim's and the controller's threads (root
#: here and in CI); without it the 1 kHz Python loop on 2 shared cores misses its periods.
RT = {'realtime_priority': 50}
#: The real-time half of the trainer-cut test runs only with NNFTSMC_RT_FAULT_TESTS=1: it is a
#: timing measurement on 2 shared cores; 2026-12-16, after the warm-start fix, 45 of 47 runs
#: passed, the failures a start-up republish the test counted (fixed) and 32 watchdog ticks of
#: a SCHED_FIFO controller that did not run for 82 ms (doc/fleet.md, *Faults measured*).
RT_CUT = os.environ.get('NNFTSMC_RT_FAULT_TESTS') == '1'
#: The trainer's warm start in the trainer-cut test, updates: it publishes every 25 of them, and
#: the warm start must outlast the test (~40 s at 100-300 updates/s).
WARM_UPDATES = 30000


def tick_gaps(times, start, end):
    """Return the gaps (s) between consecutive steady times that end inside [start, end]."""
    t = times[np.isfinite(times)]
    gaps = np.diff(t)
    inside = (t[1:] >= start) & (t[1:] <= end)
    return gaps[inside]


def check_accounting(fleet, k, state, episodes=(0,)):
    """
    Assert the trainer's counts of actor k match what its controllers sent; return both.

    Every batch sent is received or counted lost (sequence gaps), nothing else: batches +
    lost = batches sent; the rows missing are 100 per batch missing, less one for a session
    whose first batch (99 rows) is among them.  Exact when every controller saw its
    transitions acknowledged before it exited; a session that ended with batches
    unacknowledged may have lost its tail unseen (after its last batch received): then
    received + lost <= sent, and ``unseen`` says how many.
    """
    got = fleet.actor_status(k, state)
    sent = [fleet.sent(k, e) for e in episodes]
    total, rows = sum(s['batches'] for s in sent), sum(s['rows'] for s in sent)
    assert got['sessions'] == len(episodes), (got, sent)
    assert got['out_of_order'] == 0, got
    unseen = total - got['batches'] - got['lost']
    if all(s['acknowledged'] for s in sent):
        assert got['last_seq'] == sent[-1]['last_seq'], (got, sent)
        assert unseen == 0, (got, sent)
    assert 0 <= unseen and got['last_seq'] <= sent[-1]['last_seq'], (got, sent)
    firsts_missing = 100 * (got['lost'] + unseen) - (rows - got['rows'])
    assert 0 <= firsts_missing <= len(episodes), (got, sent)
    return dict(got, unseen=unseen), sent


def cut_trainer_host(fleet, k, children, seconds=5.0):
    """
    Cut the trainer host off for ``seconds`` while actor k runs; heal; wait for its end.

    Return the timeline: steady and wall times of the cut and the heal, the rows the trainer
    had taken in 1 s into the cut and at the heal (equal unless a busy trainer still works
    through its queue), and the versions actor k ran before the cut.
    """
    end = time.monotonic() + 60.0
    while not fleet.accepted(k, k) and time.monotonic() < end and children[1].running():
        time.sleep(0.2)
    assert fleet.accepted(k, k), f'arm{k} took no weights'
    # its loop runs (arm_sim starts once it sees the controller): transitions arrive
    assert fleet.wait(lambda s: fleet.rows(k, s) > 0, 30.0, k), f'arm{k}: no transitions'
    time.sleep(1.0)
    line = {'before': [v for _, v, _ in fleet.accepted(k, k)]}
    fleet.lan.partition('trainer')
    line.update(cut=time.monotonic(), cut_wall=time.time())
    time.sleep(1.0)
    line['rows_at_cut'] = fleet.rows(k)
    time.sleep(seconds - 1.0)
    line['rows_during'] = fleet.rows(k)  # the monitor is on the trainer host: still sees it
    assert all(c.running() for c in children), f'arm{k} ended before the heal'
    # the heal's times are taken before the link comes up: a message the trainer repeats
    # reaches the actor within milliseconds of it, before this process (not real-time, on
    # cores shared with SCHED_FIFO actors) would read the clock after the command returned
    line.update(heal=time.monotonic(), heal_wall=time.time())
    fleet.lan.heal('trainer')
    # a bound on a hang, not on speed: at load 7-9 (make test beside two training jobs)
    # the 20 s lockstep run had not ended 60 s after the heal
    wait_children(children, 180.0, f'arm{k} across the cut', [fleet.trainer])
    return line


@pytest.mark.skipif(REASON is not None, reason=f'no network namespaces here: {REASON}')
def test_trainer_host_cut_off_for_5_s_every_actor_keeps_controlling(tmp_path):
    """
    Actors go on with their last actor while the trainer host is away; after it all arrives.

    The trainer publishes a new version every 25 updates of its warm start, so that one can
    come after each heal; the warm start (``WARM_UPDATES``) outlasts the test, and the test
    checks that the trainer did publish between the heal and the actor's end.  (With 3,000
    updates it ended mid-test when the trainer ran fast, and after it the trainer published
    nothing for ~12 s: sessions 4-6 read those runs as a Fast DDS writer that stopped
    sending, doc/fleet.md *Faults measured*.)  Two actor hosts, one after
    the other (on 2 shared cores a lockstep actor and a 1 kHz
    real-time one side by side starve each other): a0 lockstep, a1 real time with SCHED_FIFO
    (``RT``; at nice 0 or -10 the 1 kHz loop missed periods, tripped its watchdog and once
    diverged into a latched fault on this loaded machine, cut or not).
    """
    t_start = time.monotonic()
    # lockstep runs faster than real time (1.8x in one make test): at 13 s its run ended
    # 0.35 s after the heal; 20 s leave it several seconds after the heal
    lock_s, real_s = 20.0, 13.0
    lock = write_scenarios(str(tmp_path / 'scenarios'), 2, seed=3, duration=lock_s)[0]
    real = write_scenarios(str(tmp_path / 'realtime'), 2, seed=3, duration=real_s)[1]
    lines = {}
    modes = ((0, 'lockstep'), (1, 'realtime')) if RT_CUT else ((0, 'lockstep'),)
    with LanFleet(tmp_path, ['a0', 'a1'][:len(modes)], run_id=lan_run_id(5),
                  trainer_params=(('warm_updates', WARM_UPDATES),
                                  ('publish_every', 25))) as fleet:
        lines[0] = cut_trainer_host(fleet, 0, fleet.start_actor(0, lock, episode=0))
        if RT_CUT:
            lines[1] = cut_trainer_host(fleet, 1, fleet.start_actor(
                1, real, mode='realtime', sim=RT, ctl=RT, episode=1))
        state = fleet.settle({k: (k,) for k, _ in modes})
        trainer_version = (state.get('status') or {}).get('version')
        trainer_versions = fleet.published()
    report = {'wall_s': round(time.monotonic() - t_start, 1)}
    for k, mode in modes:
        line, cut, heal = lines[k], lines[k]['cut'], lines[k]['heal']
        counters, record = fleet.sim_record(k, k)
        steps = record['rows'].shape[0]
        assert steps == round((lock_s, real_s)[k] / 0.001)  # the episode ran to its end
        # after the heal the backlog arrived, exactly counted (that nothing crosses a cut
        # link is test_netns's; here the trainer's intake during the cut is reported)
        assert fleet.rows(k, state) > line['rows_during'], f'arm{k}: none after the heal'
        assert counters['faults'] == 0, counters
        got, sent = check_accounting(fleet, k, state, (k,))
        accepted = fleet.accepted(k, k)
        versions = [v for _, v, _ in accepted]
        # its last actor while away, a newer one after the heal, versions only upward
        assert versions == sorted(set(versions)), f'arm{k}: versions not upward: {accepted}'
        assert not [v for t, v, _ in accepted
                    if line['cut_wall'] + 0.5 < t < line['heal_wall']], accepted
        after = [v for t, v, _ in accepted if t >= line['heal_wall']]
        took_newer = bool(after) and after[0] > max(line['before'])
        if not took_newer:  # the actor's fault only if the trainer had something newer
            end_wall = fleet.run_done(k, k)
            newer = [v for t, v in trainer_versions
                     if line['heal_wall'] < t < end_wall - 1.0 and v > max(line['before'])]
            assert newer, (f'arm{k}: the trainer published nothing newer between the heal '
                           f'and 1 s before the end of the run, so the test cannot check that '
                           f'the actor takes it: {trainer_versions}')
        assert took_newer, \
            f'arm{k}: no newer version after the heal: {accepted} (trainer {trainer_version})'
        published = tick_gaps(record['times'][:, 0], cut, heal)
        steps_at = record['times'][:steps, 1]
        in_cut = (steps_at >= cut) & (steps_at <= heal)
        report[f'arm{k}'] = {
            'mode': mode, 'steps': steps, 'cut_s': round(heal - cut, 2), 'trainer': got,
            'sent': sent[0], 'versions': versions, 'before_cut': line['before'],
            'rows_at_cut_1s': line['rows_at_cut'], 'rows_at_heal': line['rows_during'],
            'max_tick_gap_in_cut_s': round(float(published.max()), 4),
            'ticks_per_s_in_cut': round(float(in_cut.sum() / (heal - cut))),
            'ticks_per_s': round(float(steps / (np.nanmax(steps_at) - np.nanmin(steps_at)))),
            'counters': {n: counters[n] for n in ('commands', 'republished',
                                                  'duplicates_dropped', 'watchdog_trips',
                                                  'watchdog_ticks', 'late_ticks',
                                                  'dropped_periods')}}
        if mode == 'lockstep':
            # every tick answered exactly once; the loop never waited for a republish once
            # commands flowed (arm_sim warns at the first; before the first command it
            # republishes state 0 every 0.1 s by design, while discovery may still go on:
            # 1 in ~150 runs, 2026-12-16)
            assert counters['commands'] - counters['duplicates_dropped'] == steps
            assert 'publishing it again' not in fleet.sim_log(k, k), counters
        else:
            # a step every dt of wall time with fresh commands: the watchdog (0.05 s) never
            # engaged while the trainer was away (it does at the start, before the first
            # command, as configured)
            trips, running = watchdog_trips_from_record(record, WATCHDOG_TIMEOUT)
            commanded = steps_at > np.min(record['arrivals'])
            report[f'arm{k}'].update(
                watchdog_trips_recomputed=trips, trips_after_first_command=running,
                watchdog_ticks_in_cut=int(np.nansum(
                    record['realtime'][:steps, 2][in_cut & commanded])),
                first_command_before_cut=bool(np.min(record['arrivals']) < cut))
            assert counters['watchdog_trips'] == trips, report
            assert report[f'arm{k}']['first_command_before_cut'], report
            assert report[f'arm{k}']['watchdog_ticks_in_cut'] == 0, report
            assert float(published.max()) < WATCHDOG_TIMEOUT, report
    print('trainer host cut off:', report)
    assert report['wall_s'] < 120.0


def watchdog_trips_from_record(record, timeout):
    """
    Return how often the watchdog should have engaged: steps > ``timeout`` s after a command.

    Recomputed from the record alone (steady step times and command arrivals), as the
    configuration says (``watchdog_timeout``): engaged at a step with no valid command in
    the last ``timeout`` s; a trip is a step where it engages.
    """
    steps, arrivals = record['times'][:record['rows'].shape[0], 1], np.sort(record['arrivals'])
    last = np.searchsorted(arrivals, steps, side='left') - 1
    since = np.where(last >= 0, steps - arrivals[np.maximum(last, 0)], np.inf)
    active = since > timeout
    rising = active & ~np.r_[False, active[:-1]]
    return int(np.sum(rising)), int(np.sum(rising & (last >= 0)))


@pytest.mark.skipif(LOSS_REASON is not None, reason=f'no loss injection here: {LOSS_REASON}')
def test_ten_percent_loss_on_every_link_lockstep_completes(tmp_path):
    """10 % random loss into every host: episodes finish, all is accounted, no watchdog trip."""
    t_start = time.monotonic()
    lock_s, real_s = 3.0, 5.0
    scenarios = write_scenarios(str(tmp_path / 'scenarios'), 2, seed=5, duration=lock_s)
    real = write_scenarios(str(tmp_path / 'realtime'), 1, seed=6, duration=real_s)[0]
    report = {}
    with LanFleet(tmp_path, ['a0', 'a1'], run_id=lan_run_id(6),
                  loss=(10, True)) as fleet:
        rules = os.popen(' '.join(fleet.lan.prefix('a1') + ['nft', 'list', 'ruleset'])).read()
        assert 'numgen random mod 100 < 10 drop' in rules and 'iifname' in rules
        for episode in (0, 1):  # a lockstep fleet of two actors, two episodes
            t0 = time.monotonic()
            children = [c for k in (0, 1)
                        for c in fleet.start_actor(k, scenarios[k], episode=episode)]
            wait_children(children, 60.0, f'lockstep episode {episode} at 10 % loss',
                          [fleet.trainer])
            report[f'episode{episode}_wall_s'] = round(time.monotonic() - t0, 1)
        t0 = time.monotonic()
        wait_children(fleet.start_actor(0, real, mode='realtime', sim=RT, ctl=RT, episode=2),
                      60.0,
                      'the real-time episode at 10 % loss', [fleet.trainer])
        report['episode2_wall_s'] = round(time.monotonic() - t0, 1)
        state = fleet.settle({0: (0, 1, 2), 1: (0, 1)})
    report['wall_s'] = round(time.monotonic() - t_start, 1)
    for k in (0, 1):
        got, sent = check_accounting(fleet, k, state, (0, 1, 2) if k == 0 else (0, 1))
        report[f'arm{k}'] = {'trainer': got, 'sent': sent}
        for episode in (0, 1):
            counters, record = fleet.sim_record(k, episode)
            steps = record['rows'].shape[0]
            assert steps == round(lock_s / 0.001), (k, episode, steps)  # the episode finished
            assert counters['commands'] - counters['duplicates_dropped'] == steps
            report[f'arm{k}'][f'republished{episode}'] = counters['republished']
            # the loop is on one host: no loss, no republish once commands flow (state 0 is
            # republished every 0.1 s before the first command by design: discovery)
            assert 'publishing it again' not in fleet.sim_log(k, episode), counters
    counters, record = fleet.sim_record(0, 2)
    assert record['rows'].shape[0] == round(real_s / 0.001)
    report['realtime'] = {n: counters[n] for n in ('states', 'commands', 'watchdog_trips',
                                                   'watchdog_ticks', 'late_ticks',
                                                   'dropped_periods')}
    # the watchdog engaged exactly where no command came for watchdog_timeout s (at the start
    # before the first command, as configured) ...
    expected, running = watchdog_trips_from_record(record, WATCHDOG_TIMEOUT)
    report['realtime'].update(trips_recomputed=expected, trips_after_first_command=running)
    print('10 % loss on every link:', report)
    assert counters['watchdog_trips'] == expected, report
    # ... and never once commands flowed: the actor's loop does not cross the lossy LAN
    assert running == 0, report
    assert report['wall_s'] < 120.0
