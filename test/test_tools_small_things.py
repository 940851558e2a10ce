"""
Issue 25 item 12, the small things of the verbs (each failed on the code before).

``benchmark --help`` counts the laws it runs; a law's CSV of an earlier run does not stay
beside a new run's; ``weights-key`` is a verb; an argparse error is one line with a hint to
``--help``; a missing scenario is one ``error:`` line and exit 1 in benchmark as in bringup;
a scenario key typo is named; a bad ``bringup --param`` is one line before anything starts.
"""

import os

from nnftsmc_ros.arm.scenario import default_scenario_path, scenario_from_text, ScenarioError
from nnftsmc_ros.control.controllers import LAW_NAMES
from nnftsmc_ros.tools import cli
import pytest
import yaml

pytestmark = pytest.mark.unit


def short_scenario(tmp_path, duration=0.05):
    with open(default_scenario_path(), encoding='utf-8') as handle:
        data = yaml.safe_load(handle)
    data['duration'] = duration
    path = tmp_path / 'short.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_benchmark_help_counts_the_laws(capsys):
    assert cli.run_verb('benchmark', ['--help']) == 0
    text = ' '.join(capsys.readouterr().out.split())
    assert f'all {len(LAW_NAMES)}' in text and 'all five' not in text


def test_benchmark_removes_a_stale_law_csv(tmp_path, capsys):
    out = tmp_path / 'bench'
    out.mkdir()
    (out / 'tde_nnftsmc.csv').write_text('stale\n')
    (out / 'notes.csv').write_text('mine\n')  # not a law's: left alone
    assert cli.run_verb('benchmark', ['--scenario', short_scenario(tmp_path), '--controllers',
                                      'tsmc', '--no-figures', '--output', str(out)]) == 0
    capsys.readouterr()
    assert sorted(os.listdir(out)) == ['notes.csv', 'results.json', 'tsmc.csv']


def test_weights_key_is_a_verb(tmp_path, capsys):
    path = str(tmp_path / 'w.key')
    assert 'weights-key' in cli.VERBS and callable(cli.weights_key)
    assert cli.run_verb('weights-key', ['--output', path]) == 0
    assert capsys.readouterr().out.strip() == path
    assert cli.run_verb('weights-key', ['--output', path]) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'error:' in err and 'exists' in err


@pytest.mark.parametrize('verb, args, words', [
    ('benchmark', ['--repeat', 'x'], "argument --repeat: invalid int value: 'x'"),
    ('benchmark', ['--bogus'], 'unrecognized arguments: --bogus'),
    ('bag', [], 'the following arguments are required'),
    ('bringup', ['--law', 'nope'], "argument --law: invalid choice: 'nope'")])
def test_argparse_errors_are_one_line(verb, args, words, capsys):
    assert cli.run_verb(verb, args) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1, err
    assert err.startswith(f'nnftsmc {verb}') and ': error: ' in err and words in err, err
    assert '--help' in err and 'usage:' not in err


def test_a_missing_scenario_is_one_error_line_and_exit_1_everywhere(tmp_path, capsys):
    missing = str(tmp_path / 'nope.yaml')
    for verb, args in (('benchmark', ['--scenario', missing, '--output', str(tmp_path)]),
                       ('bringup', ['--dry-run', '--scenario', missing]),
                       ('train', ['--scenario', missing])):
        assert cli.run_verb(verb, args) == 1, verb
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and ': error: ' in err and 'nope.yaml' in err, (verb, err)
    assert not os.path.exists(os.path.join(str(tmp_path), 'results.json'))


def test_a_scenario_key_typo_is_named():
    with open(default_scenario_path(), encoding='utf-8') as handle:
        text = handle.read().replace('duration:', 'durration:', 1)
    with pytest.raises(ScenarioError) as info:
        scenario_from_text(text, 'my.yaml')
    assert str(info.value) == ("my.yaml: duration: missing (unknown key 'durration': did you "
                               "mean 'duration'?)")


@pytest.mark.parametrize('param, words', [
    ('arm_sim:torque_limit:=abc', 'torque_limit: expected a number'),
    ('arm_sim:torque_limit:=[1,', 'not valid YAML'),
    ('controller:nnftsmc.kd:=1e6', 'nnftsmc.kd = 1e+06 is outside'),
    ('controller:qos_depth:=0', 'qos_depth must be in'),
    ('controller:control_law:=bogus', "control_law 'bogus' is not one of")])
def test_a_bad_bringup_param_is_one_line_before_anything_starts(param, words, capsys):
    assert cli.run_verb('bringup', ['--dry-run', '--param', param]) == 2
    captured = capsys.readouterr()
    assert captured.out == '' and captured.err.count('\n') == 1, captured
    assert captured.err.startswith(f'bringup: error: --param {param}') and \
        words in captured.err, captured.err


def test_good_bringup_params_pass(capsys):
    for param in ('controller:nnftsmc.kd:=120', 'controller:max_state_age:=1e-1',
                  'arm_sim:torque_limit:=[100.0, 50.0]', 'arm_sim:exit_on_done:=true',
                  'controller:cpu_affinity:=[0]', 'trainer:anything:=1'):
        assert cli.run_verb('bringup', ['--dry-run', '--param', param]) == 0, param
    capsys.readouterr()
