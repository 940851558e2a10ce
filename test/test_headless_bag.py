"""headless_bag: the shipped checkpoint by default, real times, untrained runs marked."""

import json
import time

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.bags import BagReader
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.learning.training import evaluate
from nnftsmc_ros.tools import headless_bag, train_from_bags
import pytest

pytestmark = pytest.mark.unit

SECONDS = 0.3


def run(capsys, *argv):
    """Run headless_bag; return (its JSON line, stderr)."""
    assert headless_bag.main(list(argv)) == 0
    out, err = capsys.readouterr()
    return json.loads(out.strip().splitlines()[-1]), err


def test_ddpg_default_is_the_shipped_checkpoint(tmp_path, capsys):
    """Without --checkpoint, ddpg_nnftsmc runs the shipped actors (bringup's, benchmark's)."""
    line, err = run(capsys, '--law', 'ddpg_nnftsmc', '--seconds', str(SECONDS),
                    '--output', str(tmp_path / 'bag'))
    shipped = default_checkpoint_path()
    steps = int(round(SECONDS / load_scenario().dt))
    expected = evaluate(load_checkpoint(shipped)[0], steps=steps)['rms_position']
    assert line['rms_position'] == pytest.approx(expected, rel=1e-12)
    assert line['compensator'].startswith(f'{shipped} (sha256 ')
    assert 'UNTRAINED' not in err
    custom = BagReader(str(tmp_path / 'bag')).metadata['custom_data']
    assert custom['nnftsmc_ros.compensator'] == line['compensator']
    assert custom['nnftsmc_ros.law'] == 'ddpg_nnftsmc'


def test_bag_has_the_times_of_a_real_run(tmp_path, capsys):
    """Log times start now and step by dt per tick: a sensible start, duration and rate."""
    before = time.time_ns()
    run(capsys, '--law', 'nnftsmc', '--seconds', str(SECONDS), '--output', str(tmp_path / 'b'))
    after = time.time_ns()
    reader = BagReader(str(tmp_path / 'b'))
    states = [m.log_time for m in reader.messages(topics=['/joint_states'])]
    commands = [m.log_time for m in reader.messages(topics=['/effort_controller/commands'])]
    n = int(round(SECONDS / load_scenario().dt))
    assert len(states) == len(commands) == n
    assert before <= states[0] <= after
    assert [b - a for a, b in zip(states, states[1:])] == [1_000_000] * (n - 1)
    # each command 1 us after the state it answers, before the next state
    assert all(s < c < s + 1_000_000 for s, c in zip(states, commands))
    info = reader.scan()
    duration = info['duration']['nanoseconds'] * 1e-9
    assert duration == pytest.approx(SECONDS - 1e-3, abs=1e-5)
    rate = len(states) / duration
    assert 990 < rate < 1010


def test_untrained_actors_are_explicit_warned_and_marked(tmp_path, capsys):
    """--checkpoint untrained: a warning, the bag marked; train_from_bags warns about it."""
    line, err = run(capsys, '--law', 'ddpg_nnftsmc', '--seconds', str(SECONDS),
                    '--checkpoint', 'untrained', '--output', str(tmp_path / 'u'))
    assert 'warning: ddpg_nnftsmc runs UNTRAINED actors (seed 0)' in err
    assert line['compensator'] == 'untrained actors (seed 0)'
    run(capsys, '--law', 'tde_nnftsmc', '--seconds', str(SECONDS), '--output',
        str(tmp_path / 't'))
    found = train_from_bags.untrained_bags([str(tmp_path / 'u'), str(tmp_path / 't')])
    assert found == {str(tmp_path / 'u'): 'untrained actors (seed 0)'}
    code = train_from_bags.main([str(tmp_path / 'u'), '--output', str(tmp_path / 'c.npz'),
                                 '--warm-updates', '2', '--ddpg-updates', '0', '--quiet',
                                 '--batch-size', '32'])
    assert code == 0
    err = capsys.readouterr().err
    assert f'warning: {tmp_path / "u"} is a run of ddpg_nnftsmc with untrained actors' in err
    assert load_checkpoint(str(tmp_path / 'c.npz'))[1]['untrained_bags'] == found
