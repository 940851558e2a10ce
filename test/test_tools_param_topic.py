"""
Issue 25 item 6: ``nnftsmc param`` and ``nnftsmc topic`` against the package's own nodes.

arm_sim and the controller run as processes; the verbs run in this process (their own
rclpy contexts), as ``nnftsmc <verb>`` runs them.  The cases people use: list, get, set with
type checks, describe, dump to YAML and load it back (ros2's params-file format, read by
rclpy's own reader), topic list / info / type / hz with a window.
"""

import subprocess
import sys

from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens
from nnftsmc_ros.tools import cli
import pytest
import yaml

pytestmark = pytest.mark.processes

RATE_TOPIC = '/h25_param_topic/rate'
PUBLISHER = f"""
import rclpy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node('h25_rate_publisher')
pub = node.create_publisher(Float64MultiArray, {RATE_TOPIC!r}, 10)
node.create_timer(0.01, lambda: pub.publish(Float64MultiArray(data=[1.0])))
print('publishing', flush=True)
rclpy.spin(node)
"""


@pytest.fixture(scope='module')
def graph():
    """Start arm_sim (lockstep, waiting) and the controller; a 100 Hz publisher."""
    procs = []
    for node in ('arm_sim', 'controller'):
        argv, env = node_command(node)
        procs.append(subprocess.Popen(argv, env=ros_environment(env),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
    procs.append(subprocess.Popen([sys.executable, '-c', PUBLISHER], env=ros_environment(),
                                  stdout=subprocess.PIPE, start_new_session=True))
    try:
        assert procs[-1].stdout.readline().strip() == b'publishing'
        yield procs
    finally:
        stop_popens(procs, grace=5.0)


def run(capsys, verb, *args):
    """Run ``nnftsmc <verb> args`` here; return (exit code, stdout, stderr)."""
    code = cli.run_verb(verb, list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_param_list_get_describe(graph, capsys):
    code, out, err = run(capsys, 'param', 'get', '/controller', 'nnftsmc.kd', '--timeout', '60')
    assert (code, out) == (0, 'Double value is: 160.0\n'), err
    for _ in range(5):  # a new participant discovers the nodes' services progressively
        code, out, _ = run(capsys, 'param', 'list', '--spin-time', '2')
        if '/arm_sim:\n' in out and '/controller:\n' in out:
            break
    assert code == 0 and '/arm_sim:\n' in out and '/controller:\n' in out
    assert '  torque_limit\n' in out and '  nnftsmc.kd\n' in out
    code, out, _ = run(capsys, 'param', 'list', 'controller', '--param-type', '--filter',
                       'nnftsmc.')
    lines = out.splitlines()
    assert code == 0 and lines[0] == '/controller:' and '  nnftsmc.kd (type: double)' in lines
    assert all(line.startswith('  nnftsmc.') for line in lines[1:])
    assert run(capsys, 'param', 'get', 'controller', 'control_law', '--hide-type')[1] == \
        'nnftsmc\n'
    assert run(capsys, 'param', 'get', '/arm_sim', 'watchdog_torque')[1] == \
        'Double values are: [0.0, 0.0]\n'
    code, out, _ = run(capsys, 'param', 'describe', '/arm_sim', 'mode')
    assert code == 0 and 'Type: string' in out and 'Read only: true' in out
    code, _, err = run(capsys, 'param', 'get', '/controller', 'nope')
    assert code == 1 and "parameter 'nope' is not declared on /controller" in err
    code, _, err = run(capsys, 'param', 'get', '/nobody', 'x', '--timeout', '1')
    assert code == 1 and "node '/nobody' not found" in err and err.count('\n') == 1


def test_param_set_checks_types_and_reports_refusals(graph, capsys):
    get = ('param', 'get', '/controller', 'nnftsmc.kd', '--hide-type', '--timeout', '60')
    assert run(capsys, 'param', 'set', '/controller', 'nnftsmc.kd', '120')[:2] == \
        (0, 'Set parameter successful\n')  # an integer for a double
    assert run(capsys, *get)[1] == '120.0\n'
    code, _, err = run(capsys, 'param', 'set', '/controller', 'nnftsmc.kd', 'abc')
    assert code == 1 and "nnftsmc.kd is a double; 'abc' is a string" in err
    code, _, err = run(capsys, 'param', 'set', '/controller', 'nnftsmc.kd', '1e9')
    assert code == 1 and err.startswith('Setting parameter failed: nnftsmc.kd = 1e+09 is '
                                        'outside')
    code, _, err = run(capsys, 'param', 'set', '/controller', 'scenario_file', 'x.yaml')
    assert code == 1 and 'read-only' in err
    code, _, err = run(capsys, 'param', 'set', '/controller', 'publish_state', '1')
    assert code == 1 and 'publish_state is a bool; 1 is an integer' in err
    assert run(capsys, *get)[1] == '120.0\n'
    # arm_sim's torque_limit is dynamically typed: a list or a number, checked by the node.
    assert run(capsys, 'param', 'set', '/arm_sim', 'torque_limit', '[50.0, 20.0]')[0] == 0
    assert run(capsys, 'param', 'get', '/arm_sim', 'torque_limit')[1] == \
        'Double values are: [50.0, 20.0]\n'
    code, _, err = run(capsys, 'param', 'set', '/arm_sim', 'torque_limit', 'abc')
    assert code == 1 and 'torque_limit' in err
    assert run(capsys, 'param', 'set', '/controller', 'nnftsmc.kd', '160.0')[0] == 0


def test_param_dump_and_load_round_trip(graph, capsys, tmp_path):
    from rclpy.parameter import parameter_dict_from_yaml_file
    path = tmp_path / 'runs' / 'controller.yaml'  # a folder not made yet: dump makes it
    code, out, _ = run(capsys, 'param', 'dump', '/controller', '--timeout', '60')
    assert code == 0
    data = yaml.safe_load(out)
    params = data['/controller']['ros__parameters']
    assert params['nnftsmc']['kd'] == 160.0 and params['control_law'] == 'nnftsmc'
    assert run(capsys, 'param', 'dump', '/controller', '-o', str(path))[0] == 0
    assert yaml.safe_load(path.read_text()) == data
    read = parameter_dict_from_yaml_file(str(path), target_nodes=['/controller'])
    assert read['nnftsmc.kd'].value.double_value == 160.0  # rclpy reads it as a params file
    code, out, _ = run(capsys, 'param', 'load', '/controller', str(path))
    assert code == 0 and 'already have these values' in out
    params['nnftsmc']['kd'] = 130.0
    params['nnftsmc']['alpha'] = 12  # an integer for a double, as a hand-written file has it
    path.write_text(yaml.safe_dump(data))
    code, out, err = run(capsys, 'param', 'load', '/controller', str(path))
    assert code == 0 and 'Set 2 parameter(s)' in out, err
    assert run(capsys, 'param', 'get', '/controller', 'nnftsmc.kd')[1] == \
        'Double value is: 130.0\n'
    # One bad value: nothing of the file is set.
    params['nnftsmc']['kd'] = 150.0
    params['control_law'] = 'bogus'
    path.write_text(yaml.safe_dump(data))
    code, _, err = run(capsys, 'param', 'load', '/controller', str(path))
    assert code == 1 and 'none set' in err and 'bogus' in err
    assert run(capsys, 'param', 'get', '/controller', 'nnftsmc.kd')[1] == \
        'Double value is: 130.0\n'
    wild = tmp_path / 'wild.yaml'
    wild.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'warn_period': 2.0}}}))
    assert run(capsys, 'param', 'load', 'controller', str(wild))[0] == 0
    assert run(capsys, 'param', 'get', '/controller', 'warn_period')[1] == \
        'Double value is: 2.0\n'
    code, _, err = run(capsys, 'param', 'load', '/controller', str(tmp_path / 'no.yaml'))
    assert code == 1 and 'does not exist' in err
    for key, value in (('nnftsmc.kd', 160.0), ('nnftsmc.alpha', 10.0)):
        run(capsys, 'param', 'set', '/controller', key, str(value))


def test_topic_list_info_type(graph, capsys):
    # Discovery of a new participant takes seconds on a loaded machine (ros2 topic list
    # without its daemon has the same wait): first wait for the topic, then list.
    assert run(capsys, 'topic', 'type', RATE_TOPIC, '--timeout', '30')[:2] == \
        (0, 'std_msgs/msg/Float64MultiArray\n')
    for _ in range(5):  # each verb is a new participant: it may not see every one in 2 s
        code, out, _ = run(capsys, 'topic', 'list', '-t', '--spin-time', '2')
        if f'{RATE_TOPIC} [' in out and '/joint_states [' in out:
            break
    assert code == 0 and '/joint_states [sensor_msgs/msg/JointState]\n' in out
    assert f'{RATE_TOPIC} [std_msgs/msg/Float64MultiArray]\n' in out
    assert out.splitlines() == sorted(out.splitlines())
    expected = ['Type: sensor_msgs/msg/JointState', 'Publisher count: 1',
                'Subscription count: 1']
    for _ in range(5):  # the topic appears before both endpoints are discovered (load 3-5)
        code, out, _ = run(capsys, 'topic', 'info', '/joint_states', '--timeout', '30',
                           '--spin-time', '2')
        if out.splitlines() == expected:
            break
    assert code == 0 and out.splitlines() == expected
    for _ in range(5):  # discovery of both endpoints can take longer than --spin-time
        code, out, _ = run(capsys, 'topic', 'info', '/effort_controller/commands', '-v',
                           '--spin-time', '2')
        if 'Subscription count: 1' in out and 'Publisher count: 1' in out:
            break
    assert code == 0 and 'Node name: controller' in out and 'Node name: arm_sim' in out
    assert run(capsys, 'topic', 'type', '/clock')[1] == 'rosgraph_msgs/msg/Clock\n'
    code, _, err = run(capsys, 'topic', 'info', '/nope', '--timeout', '0.5')
    assert code == 1 and "topic '/nope' does not appear" in err


def test_topic_hz_with_a_window(graph, capsys):
    code, out, err = run(capsys, 'topic', 'hz', RATE_TOPIC, '--window', '50', '--duration',
                         '4', '--timeout', '30')
    assert code == 0, err
    last = out.strip().splitlines()[-2:]
    assert last[0].startswith('average rate: ') and last[1].endswith('window: 50'), out
    rate = float(last[0].split(': ')[1])
    assert 40.0 < rate < 120.0, rate  # 100 Hz published; a loaded machine may lag
    assert cli.run_verb('topic', ['hz', RATE_TOPIC, '--window', '0']) == 2
    assert capsys.readouterr().err.count('\n') == 1
