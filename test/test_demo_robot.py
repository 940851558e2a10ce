"""``demo --robot panda --quick``: the demo's job on Panda, short (issue 22 section 2)."""

import json

from nnftsmc_ros.tools import demo
import pytest

pytestmark = pytest.mark.unit

PANDA = [f'panda_joint{j + 1}' for j in range(7)]


def test_robot_options_pick_the_arms_default_scenario_and_design():
    """--robot names a shipped default scenario; the untrained actors get the arm's bounds."""
    from nnftsmc_ros.arm.scenario import default_scenario_path, load_scenario
    assert demo.robot_scenario_path('paper_arm') == default_scenario_path()
    assert demo.robot_scenario_path('panda').endswith('config/scenarios/panda_default.yaml')
    assert demo.robot_scenario_path('no_such_arm') is None
    from nnftsmc_ros.learning.arm_design import scenario_design
    design = scenario_design(load_scenario(demo.robot_scenario_path('panda')))
    assert design.a_max == (50.0,) * 7 and design.kv == (10.0,) * 7
    assert scenario_design(load_scenario(None)).a_max == (400.0, 200.0)


@pytest.mark.parametrize('args,words', [
    (['--robot', 'no_such_arm'], 'no default scenario for robot'),
    (['--robot', 'panda', '--scenario', 'x.yaml'], 'not allowed with argument'),
])
def test_bad_robot_options_are_one_usage_error(args, words, capsys, tmp_path):
    """A robot without a default scenario, or --robot with --scenario: exit 2, one line."""
    with pytest.raises(SystemExit) as stop:
        demo.main(args + ['--output', str(tmp_path / 'run')])
    assert stop.value.code == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()


def test_report_lines_for_n_joints():
    """The online checks and the console summary carry every joint."""
    m = {'rms_position': [0.01 * (j + 1) for j in range(7)],
         'rms_velocity': [0.1] * 7, 'torque_tv_per_s': [5.0] * 7}
    later = dict(m, rms_position=[0.005 * (j + 1) for j in range(7)])
    checks = demo.episode_checks([m, later])
    assert checks['improved'] and len(checks['es_change']) == 7
    assert checks['es_change'] == pytest.approx([-0.5] * 7)
    assert demo.episode_cost(m) == pytest.approx(sum(m['rms_position']) / 0.01 / 7 + 1.0)
    text = demo.checks_text(checks)[1]
    assert text.count('-50.00 %') == 7
    assert demo._summary(m).startswith('E_s = 0.0100 / 0.0200 / 0.0300 / 0.0400 / 0.0500')


@pytest.mark.processes
def test_quick_demo_on_panda(tmp_path):
    """The whole job on Panda, short: laws over ROS, results, figures and the report."""
    out = tmp_path / 'run'
    assert demo.main(['--robot', 'panda', '--quick', '--no-bags', '--output', str(out)]) == 0
    results = json.loads((out / 'results.json').read_text())
    assert results['scenario'] == 'panda_default_0.5s'
    assert set(results['controllers']) == {'nnftsmc', 'ddpg_nnftsmc'}
    for m in results['controllers'].values():
        assert len(m['rms_position']) == 7 and max(m['rms_position']) < 0.5
    report = (out / 'report.md').read_text()
    assert 'robot panda (7 joints)' in report and ', '.join(PANDA) in report
    assert "Tables 4 and 5 (ours; not the paper's scenario)" in report
    assert '| E_s7 rad |' in report
    shipped = results['checkpoint']
    if not shipped:  # no Panda checkpoint on this branch: a = 0, said in the report
        assert 'DDPG-NNFTSMC runs with a = 0' in report
        assert results['online_learning'] == []
    else:
        assert len(results['online_learning']) == 1 and 'Online learning' in report
    for name in ('fig4_positions', 'fig6_position_errors', 'fig8_torques'):
        assert (out / f'{name}.png').read_bytes()[:4] == b'\x89PNG'
    learning = json.loads((out / 'learning.json').read_text())
    assert 'DDPG-NNFTSMC, untrained actors' in learning
