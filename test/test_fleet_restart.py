"""The trainer killed and restarted from checkpoint_out: versions go on upward for the actor."""

import os
import re
import signal
import sys
import time

from nnftsmc_ros.harness.launch import ros_args, ros_environment
from nnftsmc_ros.harness.procs import ProcessGroup
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.names import TRAINER_NODE
from nnftsmc_ros.tools.fleet import (actor_params, read_monitor, start, start_actor,
                                     wait_children, wait_monitor, write_scenarios)
import pytest

pytestmark = pytest.mark.processes

ACCEPTED = re.compile(r'accepted version (\d+) \(trainer \S+, epoch (\d+)\)')


def test_trainer_sigkill_and_restart_versions_continue_upward(tmp_path):
    """SIGKILL the trainer mid-episode, restart it: the actor only ever takes newer weights."""
    # the episode must outlast the restart (importing rclpy and torch: 8-10 s under load)
    scenario = write_scenarios(str(tmp_path / 'scenarios'), 1, seed=4, duration=20.0)[0]
    key, mon = str(tmp_path / 'weights.key'), str(tmp_path / 'monitor.json')
    out = str(tmp_path / 'trainer_out.npz')
    work, logs = str(tmp_path / 'work'), str(tmp_path / 'logs')
    os.makedirs(work)
    base = load_checkpoint(default_checkpoint_path())[0].version
    args = ros_args(params=[('checkpoint_in', default_checkpoint_path()),
                            ('checkpoint_out', out), ('weights_key_file', key),
                            ('warm_updates', 200), ('publish_every', 100)])
    with ProcessGroup(output=None, log_dir=logs, sigint_timeout=5.0) as group:
        first = start(group, 'trainer1', TRAINER_NODE, args)
        group.start('monitor', [sys.executable, '-m', 'nnftsmc_ros.tools.fleet', 'monitor',
                                '--actors', '1', '--out', mon], env=ros_environment(),
                    inherit_env=False)
        assert wait_monitor(mon, lambda s: s.get('weights_seen'), 60.0, first.running)
        actor = start_actor(group, 0, actor_params(0, scenario, work, key_file=key), work)
        assert wait_monitor(mon, lambda s: (s.get('status') or {}).get('version', 0) > base,
                            90.0, actor[1].running), 'no new version before the kill'
        first.signal(signal.SIGKILL)
        time.sleep(1.0)
        saved = load_checkpoint(out)[0].version
        assert saved > base
        second = start(group, 'trainer2', TRAINER_NODE, args)
        wait_children(actor, 120.0, 'the actor across the restart', [second])
        status = read_monitor(mon).get('status') or {}
    with open(os.path.join(logs, 'arm0_controller.log'), encoding='utf-8') as f:
        accepted = [(int(v), int(e)) for v, e in ACCEPTED.findall(f.read())]
    versions = [v for v, _ in accepted]
    epochs = sorted({e for _, e in accepted})
    assert len(epochs) == 2, f'weights of both trainer runs expected, got {accepted}'
    assert versions == sorted(versions), accepted  # never an older version
    assert min(v for v, e in accepted if e == epochs[1]) >= saved  # continued from out
    assert status.get('version', 0) >= saved
