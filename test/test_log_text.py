"""Log lines name what changed: counters, the clamp said once per episode (issue 25 item 9)."""

from dataclasses import replace

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.arm.sim_loop import ArmSimCore, COUNTERS, PUBLISH
from nnftsmc_ros.log_text import changed_counters, CountersSaid, describe_checkpoint
import pytest

pytestmark = pytest.mark.unit


def test_changed_counters_names_only_what_changed():
    """First line: the non-zero counters; then the changes since, with their increments."""
    counters = dict.fromkeys(COUNTERS, 0)
    assert changed_counters(counters) == 'none'
    counters.update(states=10001, commands=10000, clamped=31)
    said = CountersSaid()
    assert said(counters) == 'states=10001, commands=10000, clamped=31'
    counters['ignored_not_running'] = 1
    assert said(counters) == 'ignored_not_running=1 (+1)'
    assert said(counters) == 'none'


def test_a_clamp_is_said_once_per_episode_at_info_with_its_counter():
    """Beyond the limit: clamped and counted every time, said once per episode (INFO)."""
    core = ArmSimCore(replace(load_scenario(), duration=0.01), 'lockstep')
    assert core.start(0.0) == PUBLISH
    core.published(0.0)
    for k in range(5):
        core.command([413.0, 213.7], 0.001 * k)
        core.published(0.001 * k)
    events = core.take_events()
    assert core.counters['clamped'] == 5
    said = [e for e in events if 'torque limit' in e[1]]
    assert len(said) == 1 and said[0][0] == 'info', events
    assert said[0][1].startswith('command (413.0, 213.7) N m beyond the torque limit: clamped '
                                 'to +/-[400.0, 200.0] N m')
    assert not any(e[0] == 'warning' for e in events)
    core.begin_episode()  # a reset: the next episode says it again
    core.start(1.0)
    core.published(1.0)
    core.command([500.0, 0.0], 1.0)
    assert [e[0] for e in core.take_events() if 'torque limit' in e[1]] == ['info']
    core.command([float('nan'), 0.0], 5.0)
    warning = [e[1] for e in core.take_events() if e[0] == 'warning']
    assert warning == ['rejected a non-finite command (nan, 0.0) (rejected_nonfinite=1)']


def test_describe_checkpoint_gives_a_short_hash(tmp_path):
    """Path and the first 12 hex digits of the SHA-256; an unreadable file says so."""
    path = tmp_path / 'c.npz'
    path.write_bytes(b'abc')
    assert describe_checkpoint(str(path)) == f'{path} (sha256 ba7816bf8f01)'
    assert describe_checkpoint(str(tmp_path / 'no.npz')).endswith(
        '(unreadable: No such file or directory)')
