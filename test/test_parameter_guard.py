"""
Issue 24, case 9: what a peer's parameter calls get from the node processes.

Every ``~/set_parameters`` call is all-or-nothing (one good and one bad value: neither is
applied), NOT_SET is refused for every parameter (rclpy would undeclare it), a long value
is cut in the reply and the log, a file parameter naming a FIFO or a device is refused at
once, and a malformed ``-p`` override at start ends every node program with one line.
Tried from outside: a client node of its own sends the raw service requests.
"""

import os
import subprocess
import time

from nnftsmc_ros.harness.launch import node_command, ros_environment
from nnftsmc_ros.harness.procs import stop_popens
import pytest

pytestmark = pytest.mark.processes

NODES = ('arm_sim', 'controller', 'trainer', 'recorder', 'player', 'foxglove_bridge',
         'composed')


def start(node, *ros_args, log=None):
    """Start a node program with ``ros_args``; output to ``log`` (a path) or a pipe."""
    argv, env = node_command(node if node != 'foxglove_bridge' else 'arm_sim')
    if node == 'foxglove_bridge':  # not a node of launch.NODE_MODULES: beside arm_sim's
        argv = ([os.path.join(os.path.dirname(argv[0]), node)] if len(argv) == 1
                else argv[:-1] + ['nnftsmc_ros.nodes.foxglove_bridge'])
    out = open(log, 'wb') if log else subprocess.PIPE
    proc = subprocess.Popen(argv + (['--ros-args', *ros_args] if ros_args else []),
                            env=ros_environment(env), stdout=out, stderr=subprocess.STDOUT,
                            start_new_session=True)
    if log:
        out.close()
    return proc


class Peer:
    """A client node in a private context that calls a node's parameter services raw."""

    def __init__(self, ros):
        """Create the client node in the ``ros`` fixture's context."""
        from rclpy.node import Node
        self.ros = ros
        self.node = ros.add(Node('h24_peer', context=ros.context))
        self.clients = {}

    def call(self, node, service, srv_type, request, timeout=30.0):
        """Call ``/<node>/<service>`` with ``request``; return (response, seconds)."""
        key = (node, service)
        if key not in self.clients:
            self.clients[key] = self.node.create_client(srv_type, f'/{node}/{service}')
        client = self.clients[key]
        assert self.ros.spin_until(lambda: client.service_is_ready(), timeout=60.0), key
        started = time.monotonic()
        future = client.call_async(request)
        assert self.ros.spin_until(future.done, timeout=timeout), key
        return future.result(), time.monotonic() - started

    def set_raw(self, node, *params):
        """Send one non-atomic SetParameters of ``params`` (rclpy Parameters or messages)."""
        from rcl_interfaces.srv import SetParameters
        msgs = [p if not hasattr(p, 'to_parameter_msg') else p.to_parameter_msg()
                for p in params]
        response, seconds = self.call(node, 'set_parameters', SetParameters,
                                      SetParameters.Request(parameters=msgs))
        return [(r.successful, r.reason) for r in response.results], seconds

    def get(self, node, *names):
        """Return the values (rclpy Python values, None for NOT_SET) of ``names``."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        response, _ = self.call(node, 'get_parameters', GetParameters,
                                GetParameters.Request(names=names))
        return [parameter_value_to_python(v) for v in response.values]


def param(name, value):
    """Return an rclpy Parameter."""
    from rclpy.parameter import Parameter
    return Parameter(name, value=value)


def not_set(name):
    """Return a Parameter message of type NOT_SET (what ``ros2 param delete`` sends)."""
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_NOT_SET))


@pytest.fixture
def graph(tmp_path):
    """Start arm_sim, controller and trainer (logs in tmp_path); stop them after."""
    logs = {n: str(tmp_path / f'{n}.log') for n in ('arm_sim', 'controller', 'trainer')}
    key = str(tmp_path / 'weights.key')
    procs = {'arm_sim': start('arm_sim', log=logs['arm_sim']),
             'controller': start('controller', log=logs['controller']),
             'trainer': start('trainer', '-p', f'weights_key_file:={key}',
                              log=logs['trainer'])}
    try:
        yield procs, logs
    finally:
        stop_popens(list(procs.values()), grace=5.0)


def test_sets_are_all_or_nothing_and_not_set_is_refused(ros, graph, tmp_path):
    procs, logs = graph
    peer = Peer(ros)
    # arm_sim: a good warn_period and a bad command_timeout in one call: neither applies.
    results, _ = peer.set_raw('arm_sim', param('warn_period', 2.0), param('command_timeout', -1.0))
    assert [ok for ok, _ in results] == [False, False], results
    assert all('command_timeout' in reason for _, reason in results), results
    assert peer.get('arm_sim', 'warn_period', 'command_timeout') == [1.0, 1.0]
    # The controller: a good gain and a bad law.
    results, _ = peer.set_raw('controller', param('nnftsmc.kd', 100.0),
                              param('control_law', 'bogus'))
    assert [ok for ok, _ in results] == [False, False], results
    assert peer.get('controller', 'nnftsmc.kd', 'control_law') == [160.0, 'nnftsmc']
    # The trainer has no checks of its own: rclpy's type check refuses tau, and gamma stays.
    results, _ = peer.set_raw('trainer', param('gamma', 0.5), param('tau', 'abc'))
    assert [ok for ok, _ in results] == [False, False], results
    assert peer.get('trainer', 'gamma')[0] != 0.5
    # NOT_SET: refused everywhere (rclpy refuses it for a statically typed parameter, the
    # guard for the dynamically typed ones); the parameter stays declared and settable.
    for node, name in (('arm_sim', 'torque_limit'), ('arm_sim', 'watchdog_torque'),
                       ('controller', 'cpu_affinity'), ('controller', 'max_state_age'),
                       ('trainer', 'bags'), ('trainer', 'gamma')):
        before = peer.get(node, name)
        results, _ = peer.set_raw(node, not_set(name))
        assert not results[0][0], (node, name, results)
        assert peer.get(node, name) == before, (node, name)
    assert 'NOT_SET' in peer.set_raw('arm_sim', not_set('torque_limit'))[0][0][1]
    results, _ = peer.set_raw('arm_sim', param('torque_limit', 50.0))
    assert results == [(True, '')], results
    assert peer.get('arm_sim', 'torque_limit') == [50.0]
    # Each alone still works (all-or-nothing is not "nothing").
    results, _ = peer.set_raw('controller', param('nnftsmc.kd', 100.0), param('warn_period', 2.0))
    assert results == [(True, ''), (True, '')], results
    assert peer.get('controller', 'nnftsmc.kd') == [100.0]
    assert all(p.poll() is None for p in procs.values()), [p.poll() for p in procs.values()]


def test_long_values_are_cut_and_file_parameters_refuse_fifos(ros, graph, tmp_path):
    procs, logs = graph
    peer = Peer(ros)
    huge = 'x' * 1_000_000
    for node, name in (('controller', 'control_law'), ('arm_sim', 'watchdog_torque'),
                       ('arm_sim', 'mode')):
        results, _ = peer.set_raw(node, param(name, huge))
        assert not results[0][0] and len(results[0][1]) <= 200, (node, len(results[0][1]))
        assert name in results[0][1], results
    fifo = str(tmp_path / 'checkpoint.npz')
    os.mkfifo(fifo)
    for path, kind in ((fifo, 'FIFO'), ('/dev/zero', 'character device'),
                       (str(tmp_path), 'directory')):
        results, seconds = peer.set_raw('controller', param('checkpoint', path))
        assert not results[0][0] and kind in results[0][1], results
        assert seconds < 10.0, seconds  # refused, never read (np.load would block)
    assert peer.get('controller', 'checkpoint') == ['']
    assert all(p.poll() is None for p in procs.values())
    stop_popens(list(procs.values()), grace=5.0)
    for node in ('controller', 'arm_sim'):
        with open(logs[node], 'rb') as f:
            lines = f.read().decode(errors='replace').splitlines()
        assert max(len(line) for line in lines) < 2000, node
        assert any('refused' in line for line in lines), node


def test_file_parameters_at_start_refuse_fifos(tmp_path):
    fifo = str(tmp_path / 'scenario.yaml')
    os.mkfifo(fifo)
    cases = [('controller', f'checkpoint:={fifo}'), ('controller', f'scenario_file:={fifo}'),
             ('arm_sim', f'scenario_file:={fifo}'), ('arm_sim', 'record_file:=/dev/null')]
    procs = [start(node, '-p', arg) for node, arg in cases]
    try:
        results = [p.communicate(timeout=90) for p in procs]
    finally:
        stop_popens(procs, grace=2.0)
    for (node, arg), proc, (out, _) in zip(cases, procs, results):
        text = out.decode(errors='replace')
        assert proc.returncode == 1, (node, arg, text)
        assert 'not a regular file' in text and 'Traceback' not in text, (node, arg, text)


@pytest.mark.parametrize('override', ['torque_limit:=[1,', 'x:="abc', 'x:=[1, 2.0]',
                                      'x:={a: 1}'])
def test_malformed_override_is_one_line_on_every_node(override):
    procs = [start(node, '-p', override) for node in NODES]
    try:
        results = [p.communicate(timeout=120) for p in procs]
    finally:
        stop_popens(procs, grace=2.0)
    for node, proc, (out, _) in zip(NODES, procs, results):
        lines = out.decode(errors='replace').strip().splitlines()
        assert proc.returncode == 1, (node, out)
        assert len(lines) == 1 and lines[0].startswith(f'{node}: error: bad parameter '
                                                       'override'), (node, lines)
