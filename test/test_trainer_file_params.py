"""
Issue 24, "Files" / case 2 for the trainer: its file parameters name regular files only.

Tried from outside: a trainer process started with a FIFO (or a device) for each of its file
parameters ends at once with one line (exit 1, no traceback) instead of blocking in a read;
a running trainer refuses a parameter set naming one, answers at once and goes on.
"""

import os

from nnftsmc_ros.harness.procs import stop_popens
import pytest
from test_parameter_guard import param, Peer, start

pytestmark = pytest.mark.processes


def test_trainer_file_parameters_refuse_fifos_at_start(tmp_path):
    fifo = str(tmp_path / 'pipe.npz')
    os.mkfifo(fifo)
    cases = [f'checkpoint_in:={fifo}', f'checkpoint_out:={fifo}', f'weights_key_file:={fifo}',
             f'scenario_file:={fifo}', f'bags_scenario:={fifo}', f'guard_scenarios:=[{fifo}]',
             f'bags:=[{fifo}]', 'checkpoint_in:=/dev/zero']
    procs = [start('trainer', '-p', arg) for arg in cases]
    try:
        results = [p.communicate(timeout=120) for p in procs]
    finally:
        stop_popens(procs, grace=2.0)
    for arg, proc, (out, _) in zip(cases, procs, results):
        text = out.decode(errors='replace')
        assert proc.returncode == 1, (arg, text)
        name = arg.split(':=')[0]
        assert f'{name}: ' in text and 'not a regular file' in text, (arg, text)
        assert 'Traceback' not in text and len(text.strip().splitlines()) == 1, (arg, text)


def test_running_trainer_refuses_a_fifo_and_answers(ros, tmp_path):
    fifo = str(tmp_path / 'pipe.yaml')
    os.mkfifo(fifo)
    log = str(tmp_path / 'trainer.log')
    proc = start('trainer', '-p', f'weights_key_file:={tmp_path / "weights.key"}', log=log)
    try:
        peer = Peer(ros)
        for name, value in (('checkpoint_in', fifo), ('checkpoint_out', '/dev/null'),
                            ('weights_key_file', fifo), ('scenario_file', fifo),
                            ('bags_scenario', fifo), ('guard_scenarios', [fifo]),
                            ('bags', [str(tmp_path), fifo])):
            before = peer.get('trainer', name)
            results, seconds = peer.set_raw('trainer', param(name, value))
            assert not results[0][0] and 'not a regular file' in results[0][1], (name, results)
            assert name in results[0][1] and seconds < 10.0, (name, results, seconds)
            assert peer.get('trainer', name) == before, name
        results, _ = peer.set_raw('trainer', param('bags', [str(tmp_path)]))  # a bag folder
        assert results == [(True, '')], results
        assert proc.poll() is None
    finally:
        stop_popens([proc], grace=5.0)
    with open(log, 'rb') as f:
        text = f.read().decode(errors='replace')
    assert 'Traceback' not in text, text
