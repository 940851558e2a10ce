"""A one-joint URDF arm through ControllerStep: the measured effort reaches the law."""

import pytest

pytestmark = pytest.mark.unit

URDF = """<robot name="pendulum">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0 0 0.25"/><mass value="1"/>
    <inertia ixx="0.02" iyy="0.02" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 0"/>
    <limit effort="20" velocity="5" lower="-3" upper="3"/></joint>
</robot>
"""

SCENARIO = """name: one_joint
robot: {urdf: arm.urdf}
duration: 0.05
dt: 0.001
initial_state: {position: [0], velocity: [0]}
reference:
  - {offset: 0, sines: [{amplitude: 0.5, frequency: 0.5, phase: 0}]}
model_error: 0.0
"""


@pytest.fixture()
def scenario(tmp_path):
    """Load the pendulum scenario from its files in tmp_path."""
    from nnftsmc_ros.arm.scenario import load_scenario
    (tmp_path / 'arm.urdf').write_text(URDF)
    (tmp_path / 'one.yaml').write_text(SCENARIO)
    return load_scenario(str(tmp_path / 'one.yaml'))


@pytest.mark.parametrize('law', ['tde_nnftsmc', 'ddpg_nnftsmc'])
def test_the_applied_effort_of_one_joint_is_the_laws_tau_prev(scenario, law):
    """set_applied of one joint: one number or a one-element sequence (step.py passes one)."""
    from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
    from nnftsmc_ros.control.step import COMMAND, ControllerStep
    gains = {name: validate_gains(name) for name in DEFAULT_GAINS}
    step = ControllerStep(scenario, law, gains)
    names = list(step.joint_names)
    assert step.step(names, [0.0], [0.0], 0).kind == COMMAND
    answer = step.step(names, [0.01], [0.1], 1, effort=[0.25])
    assert answer.kind == COMMAND and len(answer.tau) == 1
    assert step.counters['effort_ignored'] == 0
    # The same law by hand: tick 0, then tau_prev = the measured 0.25 N m, then tick 1.
    by_hand = ControllerStep(scenario, law, gains)
    by_hand.step(names, [0.0], [0.0], 0)
    assert by_hand.law.set_applied(0.25) and by_hand.law.tau_prev == (0.25,)
    assert by_hand.law.set_applied([0.25]) and by_hand.law.tau_prev == (0.25,)
    qd, dqd, ddqd = scenario.reference.sample(scenario.dt)
    assert answer.tau == tuple(by_hand.law.compute(scenario.dt, [0.01], [0.1], qd, dqd, ddqd))
