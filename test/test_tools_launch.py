"""The launcher (argv, environment, parameters, record gates), the monitor's errors, the CLI."""

import argparse
import os
import sys

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.harness import launch
from nnftsmc_ros.harness.monitor import EpisodeErrors, format_summary
from nnftsmc_ros.names import (CLOCK_TOPIC, COMMANDS_TOPIC, CONTROLLER_STATE_TOPIC,
                               GRAPH_TOPICS, JOINT_STATES_TOPIC, RECORD_GATE, REFERENCE_TOPIC,
                               TRANSITIONS_TOPIC)
from nnftsmc_ros.tools import cli
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_node_command_runs_the_package_in_use():
    """Installed executable with its site-packages, or this Python with the source tree."""
    for node in launch.NODE_MODULES:
        argv, env = launch.node_command(node)
        prefix = launch.install_prefix()
        if prefix is None:
            assert argv == [sys.executable, '-m', launch.NODE_MODULES[node]]
            assert env == {'PYTHONPATH': launch.package_root()}
        else:
            assert argv == [os.path.join(prefix, 'lib', 'nnftsmc_ros', node)]
            assert os.access(argv[0], os.X_OK)
            site = env['PYTHONPATH']
            assert os.path.isdir(os.path.join(site, 'nnftsmc_ros')), site
    with pytest.raises(launch.LaunchError, match='unknown node'):
        launch.node_command('nobody')


def test_ros_environment_isolates_runs_but_not_bringup(monkeypatch):
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    monkeypatch.setenv('PYTHONPATH', '/a:/b')
    env = launch.ros_environment({'PYTHONPATH': '/b', 'X': 1})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 100 <= int(env['ROS_DOMAIN_ID']) < 200
    assert env['PYTHONPATH'] == '/b:/a' and env['X'] == '1' and env['PYTHONUNBUFFERED'] == '1'
    own = launch.ros_environment(isolate=False)
    assert 'ROS_DOMAIN_ID' not in own and 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in own
    monkeypatch.setenv('ROS_DOMAIN_ID', '42')
    assert launch.ros_environment()['ROS_DOMAIN_ID'] == '42'  # a chosen one is kept


def test_ros_args_and_values():
    assert launch.ros_args() == []
    params = [('a', True), ('b', 2.0), ('c', ['/x', '/y']), ('d', 'text')]
    assert launch.ros_args(['/p.yaml', None], params, [('__node', 'n')]) == [
        '--ros-args', '--params-file', '/p.yaml', '-p', 'a:=true', '-p', 'b:=2.0',
        '-p', 'c:=[/x, /y]', '-p', 'd:=text', '-r', '__node:=n']
    assert launch.parse_param('controller:learn_online:=true') == (
        'controller', 'learn_online', 'true')
    assert launch.parse_param('arm_sim:x:=a:=b') == ('arm_sim', 'x', 'a:=b')
    for bad in ('controller:x=1', 'x:=1', ':x:=1', 'nobody:x:=1'):
        with pytest.raises(launch.LaunchError):
            launch.parse_param(bad)
    assert launch.truthy('True') and launch.truthy(True) and not launch.truthy('false')


def test_params_file_round_trip(tmp_path):
    import yaml
    path = launch.write_params_file(str(tmp_path / 'p.yaml'), {'arm_sim': {'mode': 'lockstep'}})
    assert yaml.safe_load(open(path)) == {'arm_sim': {'ros__parameters': {'mode': 'lockstep'}}}
    config = launch.find_config_dir()
    assert launch.params_file('arm_sim', config).endswith('arm_sim.yaml')
    assert launch.params_file('player', config) is None and launch.params_file('x', None) is None
    with pytest.raises(launch.LaunchError, match='does not exist'):
        launch.find_config_dir(str(tmp_path / 'missing'))


def test_record_gate_follows_what_the_graph_publishes():
    assert launch.record_gate() == list(RECORD_GATE) == [
        JOINT_STATES_TOPIC, CLOCK_TOPIC, COMMANDS_TOPIC, REFERENCE_TOPIC, CONTROLLER_STATE_TOPIC]
    # Bools (runners) and override text (bringup --param) mean the same.
    for off in ({'publish_reference': False, 'publish_state': False},
                {'publish_reference': 'false', 'publish_state': 'False'}):
        assert launch.record_gate(off) == [JOINT_STATES_TOPIC, CLOCK_TOPIC, COMMANDS_TOPIC]
    assert launch.record_gate({'learn_online': 'true'})[-1] == TRANSITIONS_TOPIC
    assert launch.record_gate({}, [REFERENCE_TOPIC, '/other']) == [REFERENCE_TOPIC]
    assert launch.gate_entries(['/a', '/b'], 'rec') == ['/a@rec', '/b@rec']
    assert launch.recorded_topics() == list(GRAPH_TOPICS)
    assert launch.recorded_topics(['joint_states']) == [JOINT_STATES_TOPIC]


def test_episode_errors_equal_the_benchmark_metrics():
    """The rows bringup gets from /controller/state give eq. 34 as the headless metrics."""
    scenario = load_scenario()
    steps = 400
    episode = run_episode(scenario, build_law(scenario, 'tsmc'), steps=steps)
    e1, e2 = episode.q - episode.qd, episode.dq - episode.dqd
    errors = EpisodeErrors(steps)
    assert errors.summary() is None and 'errors unknown' in format_summary(None)
    errors.add([5.0] + [0.0] * 11)  # a stale row of an earlier episode, dropped at k = 0
    for k in range(steps + 1):  # + the final state's answer (k = steps), left out
        j = min(k, steps - 1)
        row = [float(k), k * scenario.dt, 0, 0, *e1[j], *e2[j], 1.0, -2.0, 0, 0]
        errors.add(row)
        if k == 3:
            errors.add(row)  # a lockstep republish counts once
    errors.add([float('nan')] * 12)  # ignored
    summary = errors.summary()
    metrics = episode.metrics()
    assert summary['ticks'] == steps
    assert np.allclose(summary['rms_position'], metrics['rms_position'], rtol=0, atol=1e-12)
    assert np.allclose(summary['rms_velocity'], metrics['rms_velocity'], rtol=0, atol=1e-12)
    assert summary['mean_abs_a'] == [1.0, 2.0]
    text = format_summary(summary)
    assert f'E_s = {metrics["rms_position"][0]:.4f} / {metrics["rms_position"][1]:.4f}' in text
    assert f'{steps} ticks' in text and 'only' not in text
    errors.rows.pop(7)
    assert f'only {steps - 1} of {steps} ticks' in format_summary(errors.summary())


def test_run_tool_one_line_errors_and_exit_codes(capsys):
    def fails(exc):
        def main(argv):
            raise exc
        return main

    assert cli.run_tool(lambda argv: None, [], 'x') == 0
    assert cli.run_tool(lambda argv: 3, [], 'x') == 3
    cases = [(FileNotFoundError(2, 'No such file or directory', '/nope'), '/nope'),
             (ValueError('bad value\nsecond line'), 'bad value (...)'),
             (KeyError('k'), "KeyError: 'k'"), (RuntimeError(), 'RuntimeError')]
    for exc, text in cases:
        assert cli.run_tool(fails(exc), [], 'tool') == 1
        err = capsys.readouterr().err
        assert err.startswith('tool: error: ') and text in err and err.count('\n') == 1, err
    assert cli.run_tool(fails(KeyboardInterrupt()), [], 'tool') == 130
    assert cli.run_tool(fails(SystemExit(2)), [], 'tool') == 2


def test_cli_verbs_and_aliases(capsys):
    assert cli.main([]) == 2 and cli.main(['--help']) == 0
    out = capsys.readouterr().out
    assert all(f'  {verb} ' in out for verb in cli.VERBS)
    assert cli.main(['nope']) == 2 and 'unknown verb' in capsys.readouterr().err
    for name, verb in cli.ALIASES.items():
        assert callable(getattr(cli, name)) and verb in cli.VERBS
    assert cli.main(['bag', 'info', '/nonexistent/bag']) == 1
    err = capsys.readouterr().err
    assert 'does not exist' in err and 'Traceback' not in err


#: Verbs whose modules import rclpy (their --help test is in the ros tier).
ROS_VERBS = ('echo', 'plot', 'send', 'param', 'topic')


@pytest.mark.parametrize('verb', [pytest.param(v, marks=pytest.mark.ros) if v in ROS_VERBS
                                  else v for v in sorted(cli.VERBS)])
def test_every_help_shows_the_defaults(verb, capsys, monkeypatch):
    """Each option that has a default (not a flag, not required) says it in --help."""
    parsers = []
    original = argparse.ArgumentParser.parse_args

    def capture(self, args=None, namespace=None):
        parsers.append(self)
        return original(self, args, namespace)

    monkeypatch.setattr(argparse.ArgumentParser, 'parse_args', capture)
    assert cli.run_verb(verb, ['--help']) == 0
    text = capsys.readouterr().out
    assert parsers, verb
    # The rendered help, one block per option (from '  -x' to the next option).
    blocks, current = {}, None
    for line in text.splitlines():
        stripped = line.strip()
        if line.startswith('  -'):
            current = stripped.split()[0].rstrip(',')
            blocks[current] = stripped
        elif current and line.startswith('    ') and stripped:
            blocks[current] += ' ' + stripped
        else:
            current = None
    checked = 0
    for action in parsers[0]._actions:
        if (action.option_strings and action.nargs != 0 and not action.required
                and action.default is not argparse.SUPPRESS):
            block = blocks[action.option_strings[0]]
            assert 'default' in block.lower(), (verb, block)
            checked += 1
    assert checked >= 1 or verb in ('bag', 'param', 'topic'), verb  # subcommands only


def test_train_never_overwrites_the_shipped_checkpoint_by_default(tmp_path, capsys):
    """The --output default of train is outside checkpoints/; bad paths fail at once."""
    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    from nnftsmc_ros.tools import train
    output = train.build_parser().parse_args([]).output
    assert os.path.abspath(output) != default_checkpoint_path()
    assert 'checkpoints' not in output.split(os.sep)
    assert cli.run_verb('train', ['--scenario', str(tmp_path / 'missing.yaml')]) == 1
    assert cli.run_verb('train', ['--output', str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert 'missing.yaml' in err and 'is a directory' in err and 'Traceback' not in err


@pytest.mark.parametrize('tail', ['', "raise ImportError('as numpy does')"])
def test_ctrl_c_while_a_verb_loads_is_an_interruption(tmp_path, monkeypatch, capsys, tail):
    """A SIGINT in the verb's import: 'interrupted', 130, even if it became an ImportError."""
    (tmp_path / 'slow_verb.py').write_text(
        'import os\nimport signal\nos.kill(os.getpid(), signal.SIGINT)\n' + tail + '\n'
        'def main(argv=None):\n    return 0\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.VERBS, 'slow', ('slow_verb',) + tuple(cli.VERBS['train'][1:]))
    monkeypatch.delitem(sys.modules, 'slow_verb', raising=False)
    assert cli.run_verb('slow', []) == 130
    err = capsys.readouterr().err
    assert err.strip() == 'nnftsmc slow: interrupted' and 'cannot load' not in err
    assert cli._import_holding_sigint('os')[2] is False  # the holder is gone after each import
