"""The demo's pieces in a short configuration: one short online episode, one controller."""

import json
import os

from nnftsmc_ros.bags import BagReader
from nnftsmc_ros.tools.demo import main as demo_main
import pytest

pytestmark = pytest.mark.processes


def test_short_demo_writes_report_results_bags_and_figures(tmp_path):
    out = tmp_path / 'run'
    assert demo_main(['--episodes', '1', '--duration', '0.5', '--controllers', 'nnftsmc',
                      '--output', str(out)]) == 0
    results = json.loads((out / 'results.json').read_text())
    assert set(results['controllers']) == {'nnftsmc'}
    assert results['scenario'] == 'paper_default_0.5s'
    assert len(results['online_learning']) == 1
    report = (out / 'report.md').read_text()
    for heading in ('Table 4', 'Table 5', 'Chattering', 'Online learning', 'What learning adds'):
        assert heading in report
    for name in ('fig4_positions.png', 'fig8_torques.png', 'training_curve.png',
                 'nnftsmc.csv', 'online_compensator.npz'):
        assert (out / name).stat().st_size > 0, name
    # One bag per run, complete from tick 0: 500 ticks plus the final state, each answered.
    assert sorted(os.listdir(out / 'bags')) == ['nnftsmc', 'online_episode_1']
    for bag in ('nnftsmc', 'online_episode_1'):
        counts = {}
        for msg in BagReader(str(out / 'bags' / bag)).messages():
            counts[msg.topic] = counts.get(msg.topic, 0) + 1
        assert counts['/joint_states'] == 501, (bag, counts)
        assert counts['/effort_controller/commands'] == 501, (bag, counts)
        assert counts['/reference'] == 501, (bag, counts)
        assert os.path.isfile(out / 'bags' / bag / 'metadata.yaml')
    assert (out / 'bags' / 'nnftsmc' / 'metadata.yaml').read_text().count('version: 9') == 1
