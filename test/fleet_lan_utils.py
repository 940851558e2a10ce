"""
Shared set-up of the fleet fault tests: a trainer host and actor hosts on a netns LAN.

::

    with LanFleet(tmp_path, ['a0', 'a1'], run_id=lan_run_id(2)) as fleet:
        fleet.start_actor(0, scenario)                  # lockstep on host a0
        fleet.start_actor(1, scenario, mode='realtime')  # on host a1
        fleet.lan.partition('trainer')
        ...
    fleet.sim_record(0)    # arm_sim's counters and per-tick times of actor 0

The trainer and the fleet monitor (``fleet monitor``, its status in ``monitor.json``) run on
host ``trainer``; actor k (``arm_sim`` + ``controller`` in ``/armk``) on host ``ak``.  Leaving
the block stops every process and removes the LAN, also on a failure.
"""

import json
import os
import re
import sys
import time

from nnftsmc_ros.harness import netns
from nnftsmc_ros.harness.launch import ros_args, ros_environment
from nnftsmc_ros.harness.procs import ProcessGroup
from nnftsmc_ros.learning.compensator import default_checkpoint_path
from nnftsmc_ros.names import ARM_SIM_NODE, CONTROLLER_NODE, TRAINER_NODE
from nnftsmc_ros.tools.fleet import (actor_params, namespace, read_monitor, settle, start,
                                     start_actor, wait_monitor)
import numpy as np

#: A controller's log line for weights it took: (wall time s, version, epoch).
ACCEPTED = re.compile(r'\[(\d+\.\d+)\] \[[^\]]*\]: actor weights: accepted version (\d+) '
                      r'\(trainer \S+, epoch (\d+)\)')
#: The controller's end-of-run line.
RUN_DONE = re.compile(r'\[(\d+\.\d+)\] \[[^\]]*\]: run done')
#: The controller's exit line: batches sent, last sequence number, rows sent.
SENT = re.compile(r'transitions sent: (\d+) batches \(seq 0\.\.(-?\d+)\), (\d+) rows, '
                  r'(all|NOT all) acknowledged')


def lan_run_id(k):
    """
    Return LAN number ``k`` (0-7) of this test process: a ``netns.TestLan`` run_id.

    ``pid % 7500 * 8 + k`` (TestLan keeps run_id % 60000): two processes whose ids differ by
    less than 7,500 (the xdist workers of one run) never make a LAN of the same names and
    subnet, which ``pid + k`` did not promise (pid 100's LAN 7 was pid 107's LAN 0).
    """
    assert 0 <= k < 8, k
    return os.getpid() % 7500 * 8 + k


class LanFleet:
    """A trainer host + actor hosts (network namespaces), the trainer and monitor started."""

    def __init__(self, tmp_path, actor_hosts, run_id, trainer_params=(('warm_updates', 300),),
                 loss=None):
        """Plan it; ``loss``: (percent, lan_only) set on every host before anything starts."""
        self.dir = str(tmp_path)
        self.key = os.path.join(self.dir, 'weights.key')
        self.monitor_file = os.path.join(self.dir, 'monitor.json')
        self.work = os.path.join(self.dir, 'work')
        self.log_dir = os.path.join(self.dir, 'logs')
        os.makedirs(self.work, exist_ok=True)
        self.lan = netns.TestLan(['trainer'] + list(actor_hosts), run_id=run_id)
        self.trainer_params = [('checkpoint_in', default_checkpoint_path()),
                               ('weights_key_file', self.key)] + list(trainer_params)
        self.loss = loss
        self.group = self.trainer = None
        self.actors = {}  # k: [controller, arm_sim] of its latest episode
        self.episodes = {}  # episode: its ProcessGroup (logs in logs/episode<e>)

    def __enter__(self):
        """Make the LAN; start the trainer and the monitor; wait for the first weights."""
        self.lan.up()
        try:
            if self.loss:
                for host in self.lan.hosts:
                    self.lan.set_loss(host, self.loss[0], lan_only=self.loss[1])
            lan_env = self.lan.env()
            self.env = {k: lan_env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                                'FASTDDS_BUILTIN_TRANSPORTS')}
            self.group = ProcessGroup(output=None, log_dir=self.log_dir, sigint_timeout=5.0)
            self.group.__enter__()
            prefix = self.lan.prefix('trainer')
            self.trainer = start(self.group, TRAINER_NODE, TRAINER_NODE,
                                 ros_args(params=self.trainer_params), prefix, self.env)
            self.group.start('monitor', prefix + [
                sys.executable, '-m', 'nnftsmc_ros.tools.fleet', 'monitor', '--actors', '1',
                '--out', self.monitor_file], env=ros_environment(self.env), inherit_env=False)
            if not wait_monitor(self.monitor_file, lambda s: s.get('weights_seen'), 60.0,
                                self.trainer.running):
                raise RuntimeError('no trainer weights within 60 s: ' + self.trainer.describe())
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc):
        """Stop every process, then remove the LAN."""
        try:
            for group in [*self.episodes.values(), self.group]:
                if group is not None:
                    group.__exit__(None, None, None)
        finally:
            self.lan.down()
        return False

    def _dir(self, kind, episode):
        return os.path.join(self.work if kind == 'work' else self.log_dir, f'episode{episode}')

    def start_actor(self, k, scenario, mode='lockstep', sim=None, ctl=None, episode=0,
                    nice=0):
        """
        Start actor k on host ``ak``; return its [controller, arm_sim].

        ``sim``, ``ctl``: extra parameters of its arm_sim and controller; ``nice``: run both
        at this niceness (e.g. -10: a real-time actor ahead of the trainer and other work).
        """
        if episode not in self.episodes:
            self.episodes[episode] = ProcessGroup(output=None,
                                                  log_dir=self._dir('logs', episode),
                                                  sigint_timeout=5.0)
        work = self._dir('work', episode)
        os.makedirs(work, exist_ok=True)
        params = actor_params(k, scenario, work, key_file=self.key)
        sim_params = params[f'{namespace(k)}/{ARM_SIM_NODE}']
        sim_params['mode'] = mode
        sim_params.update(sim or {})
        params[f'{namespace(k)}/{CONTROLLER_NODE}'].update(ctl or {})
        prefix = self.lan.prefix(f'a{k}') + (['nice', '-n', str(int(nice))] if nice else [])
        self.actors[k] = start_actor(self.episodes[episode], k, params, work, prefix, self.env)
        return self.actors[k]

    def state(self):
        """Return what the monitor wrote last; the trainer's status is under 'status'."""
        return read_monitor(self.monitor_file)

    def actor_status(self, k, state=None):
        """Return the trainer's counts for actor k (batches, rows, lost, last_seq, ...)."""
        state = self.state() if state is None else state
        return ((state.get('status') or {}).get('actors') or {}).get(f'arm{k}', {})

    def rows(self, k, state=None):
        """Return the transition rows of actor k that the trainer received so far."""
        return self.actor_status(k, state).get('rows', 0)

    def wait(self, predicate, timeout, k):
        """Wait until ``predicate(state)`` while actor k's arm_sim runs; the state or None."""
        return wait_monitor(self.monitor_file, predicate, timeout, self.actors[k][1].running)

    def sim_record(self, k, episode=0):
        """Return (counters, record arrays) of actor k's arm_sim npz (after its exit)."""
        with np.load(os.path.join(self._dir('work', episode), f'arm{k}_arm_sim.npz')) as sim:
            return json.loads(str(sim['counters'])), {n: sim[n] for n in sim.files}

    def sim_log(self, k, episode=0):
        """Return actor k's arm_sim log."""
        path = os.path.join(self._dir('logs', episode), f'arm{k}_{ARM_SIM_NODE}.log')
        with open(path, encoding='utf-8', errors='replace') as f:
            return f.read()

    def controller_log(self, k, episode=0):
        """Return actor k's controller log."""
        path = os.path.join(self._dir('logs', episode), f'arm{k}_{CONTROLLER_NODE}.log')
        with open(path, encoding='utf-8', errors='replace') as f:
            return f.read()

    def accepted(self, k, episode=0):
        """Return [(wall time s, version, epoch)] of the weights actor k's controller took."""
        return [(float(t), int(v), int(e))
                for t, v, e in ACCEPTED.findall(self.controller_log(k, episode))]

    def run_done(self, k, episode=0):
        """Return the wall time (s) at which actor k's controller saw its run end (or None)."""
        found = RUN_DONE.findall(self.controller_log(k, episode))
        return float(found[0]) if found else None

    def published(self):
        """Return [(wall time s, version)] of each version the monitor saw the trainer publish."""
        state, out = self.state(), []
        for entry in state.get('history') or []:
            if entry.get('version') is not None and (not out or entry['version'] != out[-1][1]):
                out.append((float(state['started']) + float(entry['t']), int(entry['version'])))
        return out

    def sent(self, k, episode=0):
        """Return {'batches', 'last_seq', 'rows', 'acknowledged'} of actor k's controller."""
        found = SENT.findall(self.controller_log(k, episode))
        assert found, f'arm{k}: no "transitions sent" line in the controller log'
        batches, last_seq, rows, acked = found[-1]
        return {'batches': int(batches), 'last_seq': int(last_seq), 'rows': int(rows),
                'acknowledged': acked == 'all'}

    def settle(self, episodes, timeout=45.0):
        """
        Return the monitor's state once the trainer took what the actors sent, or at timeout.

        ``episodes``: {k: episodes of actor k}; waits until batches + lost of each actor
        reach what its controllers sent (a busy trainer may still work through its queue
        when they exit), then until the counts stay still for 2 s.
        """
        sent = {k: sum(self.sent(k, e)['batches'] for e in eps) for k, eps in episodes.items()}
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            state = self.state()
            counts = {k: self.actor_status(k, state) for k in sent}
            if all(c.get('batches', 0) + c.get('lost', 0) >= sent[k] for k, c in counts.items()):
                break
            time.sleep(0.25)
        return settle(self.monitor_file)
