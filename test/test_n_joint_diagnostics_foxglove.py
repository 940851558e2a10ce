"""/diagnostics and the Foxglove layout for n joints, named by the model's joints (issue 22)."""

import json
import os
import re

from nnftsmc_ros.ros import foxglove_channels as fc
from nnftsmc_ros.ros.diagnostics import (arm_sim_joint_values, controller_joint_values,
                                         joint_values, key_values, make_status, status_dict)
import pytest
from scenario_files import ROOT, short_scenario

pytestmark = pytest.mark.unit

PANDA = tuple(f'panda_joint{j + 1}' for j in range(7))


def test_joint_values_are_named_by_the_joint_joint_by_joint():
    """Keys '<joint> <label> (<unit>)', each joint's values together; None left out."""
    values = joint_values(PANDA, [('position', 'rad', [0.1 * j for j in range(7)]),
                                  ('s', '', [1.0] * 7), ('a', 'N m', None)])
    assert list(values)[:3] == ['panda_joint1 position (rad)', 'panda_joint1 s',
                                'panda_joint2 position (rad)']
    assert len(values) == 14 and values['panda_joint7 position (rad)'] == pytest.approx(0.6)
    with pytest.raises(ValueError, match='effort: 2 values for 7 joints'):
        joint_values(PANDA, [('effort', 'N m', [0.0, 1.0])])
    status = make_status('arm_sim', 'OK', 'running', values)
    assert status_dict(status)[2]['panda_joint3 position (rad)'] == '0.2'


def test_arm_sim_diagnostics_of_panda(tmp_path):
    """arm_sim's status on Panda: q, dq, the applied torque and the limit of each joint."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.arm.sim_loop import ArmSimCore
    scenario = load_scenario(short_scenario(tmp_path, 'panda_default', 0.1))
    core = ArmSimCore(scenario, 'lockstep')
    values = arm_sim_joint_values(core)
    assert len(values) == 4 * 7
    for j, joint in enumerate(PANDA):
        assert values[f'{joint} position (rad)'] == scenario.position[j]
        assert values[f'{joint} velocity (rad/s)'] == 0.0
        assert values[f'{joint} effort (N m)'] == 0.0
    limits = [values[f'{joint} torque limit (N m)'] for joint in PANDA]
    assert limits == [87.0] * 4 + [12.0] * 3  # Panda's URDF effort limits
    level, _, status_values = core.status()
    pairs = dict(key_values(dict(status_values, **values)))
    assert pairs['panda_joint5 torque limit (N m)'] == '12.0'


def test_controller_diagnostics_of_panda(tmp_path):
    """The controller's status on Panda: e1, e2, s, tau and a of each joint after a tick."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.controllers import validate_gains
    from nnftsmc_ros.control.step import COMMAND, ControllerStep
    scenario = load_scenario(short_scenario(tmp_path, 'panda_default', 0.1))
    gains = {'ddpg_nnftsmc': validate_gains('ddpg_nnftsmc')}
    step = ControllerStep(scenario, 'ddpg_nnftsmc', gains)
    assert controller_joint_values(step) == {}  # nothing answered yet
    q = [p + 0.01 for p in scenario.position]
    answer = step.step(PANDA, q, [0.0] * 7, 0)
    assert answer.kind == COMMAND
    values = controller_joint_values(step)
    qd, _ = step.reference
    for j, joint in enumerate(PANDA):
        assert values[f'{joint} e1 (rad)'] == pytest.approx(q[j] - qd[j])
        assert values[f'{joint} tau (N m)'] == answer.tau[j]
        assert values[f'{joint} a (N m)'] == 0.0  # no compensator: a = 0
        assert f'{joint} s' in values and f'{joint} e2 (rad/s)' in values
    assert len(values) == 5 * 7


def _evaluate(path, samples):
    """Evaluate a Foxglove message path '/topic.field[i]' on sample arrays {topic: {field}}."""
    topic, field, index = re.fullmatch(r'(/[\w/]+)\.(\w+)\[(\d+)\]', path).groups()
    return samples[topic][field][int(index)]


@pytest.mark.parametrize('robot', ['ur5', 'panda'])
def test_layout_of_a_urdf_arm(robot):
    """One q plot per joint named by it; e1, tau, a of every joint; the shipped file equals it."""
    from nnftsmc_ros.control.step import state_layout
    names = fc.robot_joint_names(robot)
    n = len(names)
    layout = fc.build_layout(names)
    plots = {k: v for k, v in layout['configById'].items() if k.startswith('Plot!')}
    assert len(plots) == n + 4
    assert [plots[f'Plot!q_{joint}']['title'] for joint in names] == [
        f'{joint}: q vs q_d (rad)' for joint in names]
    state = [float(i) for i in range(len(state_layout(n)))]  # entry i holds i
    samples = {'/joint_states': {'position': [10.0 + j for j in range(n)]},
               '/reference': {'position': [20.0 + j for j in range(n)]},
               '/controller/state': {'data': state},
               '/effort_controller/commands': {'data': [30.0 + j for j in range(n)]}}
    for j, joint in enumerate(names):
        q, qd = plots[f'Plot!q_{joint}']['paths']
        assert (_evaluate(q['value'], samples), _evaluate(qd['value'], samples)) == (
            10.0 + j, 20.0 + j)
    layout_names = state_layout(n)
    for panel, name in (('errors', 'e1_{}'), ('compensation', 'a{}')):
        got = [layout_names[int(_evaluate(p['value'], samples))]
               for p in plots[f'Plot!{panel}']['paths']]
        assert got == [name.format(j + 1) for j in range(n)], panel
    taus = [_evaluate(p['value'], samples) for p in plots['Plot!torques']['paths']]
    assert taus == [30.0 + j for j in range(n)]
    version = plots['Plot!version']['paths'][0]['value']
    assert layout_names[int(_evaluate(version, samples))] == 'compensator_version'

    def leaves(tree):
        if isinstance(tree, str):
            return [tree]
        return leaves(tree['first']) + leaves(tree['second'])

    assert sorted(leaves(layout['layout'])) == sorted(layout['configById'])
    shipped = os.path.join(ROOT, fc.layout_file(robot))
    with open(shipped, encoding='utf-8') as f:
        assert json.load(f) == layout, f'regenerate {shipped} (doc/foxglove.md)'


def test_paper_layout_unchanged_and_layout_files():
    """The paper arm's layout is today's file byte for byte; other arms get theirs or a hint."""
    with open(os.path.join(ROOT, fc.layout_file()), encoding='utf-8') as f:
        assert f.read() == json.dumps(fc.build_layout(), indent=2) + '\n'
    assert fc.layout_file('paper_arm') == 'config/foxglove/nnftsmc_layout.json'
    assert fc.layout_file('panda') == 'config/foxglove/nnftsmc_layout_panda.json'
    with pytest.raises(ValueError, match="no Foxglove layout is shipped for 'kinova'"):
        fc.layout_file('kinova')
    assert 'python -m nnftsmc_ros.ros.foxglove_channels kinova' in fc.layout_hint('kinova')
    assert fc.main(['no_such_arm']) == 1


@pytest.mark.processes
def test_diagnostics_over_ros_name_pandas_joints(tmp_path):
    """arm_sim and the controller on Panda publish /diagnostics with per-joint values."""
    import subprocess
    from diagnostic_msgs.msg import DiagnosticArray
    from nnftsmc_ros.harness.launch import node_command, ros_environment
    from nnftsmc_ros.harness.procs import stop_popens
    from rclpy.node import Node
    from ros_graph_test_utils import Ros
    # The test listens until both statuses came (a long run, stopped at the end), rather
    # than recording a short run: in a CI run on two workers the recorder's subscription had
    # not matched the controller's publisher by the end of a 2 s run (discovery under load).
    path = short_scenario(tmp_path, 'panda_default', 120.0)
    keys = {}

    def on_diagnostics(msg):
        for status in msg.status:
            keys.setdefault(status.name, set()).update(kv.key for kv in status.values)

    def found():
        sim = next((v for name, v in keys.items() if name.startswith('arm_sim')), None)
        ctl = next((v for name, v in keys.items() if 'control loop' in name), None)
        # The controller's per-joint values come with its first computed tick: wait for them
        # (a status sent before arm_sim's first state has none).
        ticked = ctl is not None and f'{PANDA[-1]} e1 (rad)' in ctl
        return (sim, ctl) if sim and ticked else None

    log = open(tmp_path / 'nodes.log', 'wb')
    procs, harness = [], Ros()
    try:
        node = harness.add(Node('diagnostics_listener', context=harness.context))
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
        for name, law in (('controller', ['-p', 'control_law:=nnftsmc']), ('arm_sim', [])):
            argv, env = node_command(name)
            procs.append(subprocess.Popen(
                argv + ['--ros-args', '-p', f'scenario_file:={path}',
                        '-p', 'diagnostics_period:=0.1'] + law,
                env=ros_environment(env), stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True))
        got = harness.spin_until(found, 90.0)
    finally:
        stop_popens(procs)
        log.close()
        harness.close()
    assert got, (f'statuses received: {sorted(keys)}\n'
                 + (tmp_path / 'nodes.log').read_text(errors='replace'))
    sim, ctl = got
    for joint in PANDA:
        assert {f'{joint} position (rad)', f'{joint} torque limit (N m)'} <= sim
        assert {f'{joint} e1 (rad)', f'{joint} tau (N m)'} <= ctl
