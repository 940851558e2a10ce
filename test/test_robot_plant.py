"""The n-joint plant, the scenario's robot key and the shipped URDF-arm scenarios (issue 22)."""

import glob
import os

from nnftsmc_ros.arm.dynamics import ArmParameters, NominalModel, Plant
from nnftsmc_ros.arm.robot_model import PaperArmModel, RobotModelError
from nnftsmc_ros.arm.robot_plant import (BatchRobotPlant, plant_and_model, RobotPlant,
                                         RobotPlantParameters)
from nnftsmc_ros.arm.scenario import load_scenario, scenario_from_dict, ScenarioError
from nnftsmc_ros.arm.trajectory import JointReference, MultiSineReference, Sine
from nnftsmc_ros.arm.urdf_model import UrdfModel
from nnftsmc_ros.package_files import find_shipped_file
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER_URDF = find_shipped_file('config', 'robots', 'paper_arm.urdf')
RATED = {'ur5': 5.0, 'panda': 3.0}


@pytest.mark.parametrize('robot, dt, steps', [('ur5', 1e-3, 1000), ('panda', 1e-3, 1000),
                                              (PAPER_URDF, 1e-3, 1000),
                                              ('kinova', 2.5e-4, 2000)])
def test_energy_is_conserved_without_friction_disturbance_or_torque(robot, dt, steps):
    """
    RK4 over 1 s at 1 ms: |dE| <= 1e-5 J (measured here: <= 1.5e-6 J, Panda).

    Kinova's light wrist spins up to 220 rad/s within 0.5 s of free fall (its continuous
    joints wrap past +-pi): 0.25 ms over 0.5 s, measured 7e-7 J (4.5e-4 J at 1 ms).
    """
    model = UrdfModel.load(robot)
    free = RobotPlantParameters(viscous=0.0, friction=0.0, disturbance_amplitude=0.0)
    plant = RobotPlant(model, free, dt=dt, torque_limit=None)
    plant.reset(model.neutral() + 0.3, np.linspace(-1.0, 1.0, model.n))
    e0 = plant.energy()
    for _ in range(steps):
        plant.step_joints(np.zeros(model.n))
    assert abs(plant.energy() - e0) <= 1e-5
    assert np.max(np.abs(np.array(plant.position) - model.neutral() - 0.3)) > 0.5  # it moved
    # friction takes energy out: the check above can fail
    rubbing = RobotPlant(model, RobotPlantParameters(viscous=0.5, friction=0.5), dt, None)
    rubbing.reset(model.neutral() + 0.3, np.linspace(-1.0, 1.0, model.n))
    for _ in range(steps):
        rubbing.step_joints(np.zeros(model.n))
    assert rubbing.energy() < e0 - 0.01


def test_urdf_plant_of_the_paper_arm_follows_the_closed_form_plant():
    """paper_arm.urdf + Coulomb 2 (its <dynamics>) + 10 sin(dq) is eq. 1's plant (1e-9 rad)."""
    model = UrdfModel.load(PAPER_URDF)
    urdf = RobotPlant(model, RobotPlantParameters(disturbance_amplitude=10.0), dt=0.001)
    closed = Plant(ArmParameters(), dt=0.001, torque_limit=(400.0, 200.0))
    for plant in (urdf, closed):
        plant.reset((0.2, -0.1), (0.0, 0.5))
    clamps = 0
    for k in range(2000):
        q_d = np.array([np.sin(k * 0.001), np.cos(k * 0.001)])
        tau = 900.0 * (q_d - np.array(closed.position)) - 30.0 * np.array(closed.velocity)
        applied = urdf.step_joints(tau)
        assert np.array(closed.step_joints(tau)).tolist() == applied.tolist()
        clamps += bool(np.any(np.abs(tau) > [400.0, 200.0]))
        assert np.max(np.abs(np.array(urdf.position) - closed.position)) < 1e-9
        assert np.max(np.abs(np.array(urdf.velocity) - closed.velocity)) < 1e-7
    assert clamps > 0 and urdf.clamped == clamps


def test_clamps_are_applied_and_counted():
    model = UrdfModel.load('panda')
    plant = RobotPlant(model, dt=0.001)
    tau = np.array([100.0, 0.0, -90.0, 1.0, 12.5, 0.0, -20.0])
    applied = plant.step_joints(tau)
    assert applied.tolist() == [87.0, 0.0, -87.0, 1.0, 12.0, 0.0, -12.0]
    assert plant.clamped == 1 and plant.clamped_joints.tolist() == [1, 0, 1, 0, 1, 0, 1]
    plant.step_joints(np.zeros(7))
    assert plant.clamped == 1
    loose = RobotPlant(model, dt=0.001, torque_limit=None)
    assert loose.step_joints(tau).tolist() == tau.tolist() and loose.clamped == 0
    assert RobotPlant(model, torque_limit=5.0).torque_limit.tolist() == [5.0] * 7


def test_bad_commands_leave_the_state_untouched():
    plant = RobotPlant(UrdfModel.load('ur5'), dt=0.001)
    plant.reset([0.1] * 6, [0.0] * 6)
    before = plant.position, plant.velocity
    with pytest.raises(RobotModelError, match='torque: expected 6 values'):
        plant.step_joints([1.0, 2.0])
    with pytest.raises(RobotModelError, match='torque must be finite'):
        plant.step_joints([1.0, 2.0, float('nan'), 0.0, 0.0, 0.0])
    with pytest.raises(RobotModelError, match='initial position: expected 6 values'):
        plant.reset([0.0] * 7, [0.0] * 6)
    assert (plant.position, plant.velocity) == before


def _batch_against_singles(model, params, q0, steps, torque, seed):
    """Step a BatchRobotPlant and one RobotPlant per arm alike; return (batch, singles)."""
    batch = BatchRobotPlant(model, params, dt=0.001)
    singles = [RobotPlant(model, p, dt=0.001) for p in params]
    batch.reset(q0, np.zeros(q0.shape))
    for plant, q in zip(singles, q0):
        plant.reset(q, np.zeros(model.n))
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        tau = rng.uniform(-torque, torque, q0.shape)
        batch.step(tau)
        for plant, t in zip(singles, tau):
            plant.step_joints(t)
    single_state = np.array([np.concatenate([p.q, p.dq]) for p in singles])
    assert np.max(np.abs(batch.state - single_state) / (1.0 + np.abs(single_state))) < 1e-12
    assert batch.clamped.tolist() == [p.clamped for p in singles]
    return batch, singles


def test_batch_plant_matches_single_plants():
    model = UrdfModel.load('panda')
    params = [RobotPlantParameters(payload_mass=m, disturbance_amplitude=d, friction=f)
              for m, d, f in ((0.0, 0.0, None), (1.5, 2.0, 0.5), (3.0, 1.0, [0.1] * 7))]
    q0 = model.neutral() + np.random.default_rng(5).uniform(-0.2, 0.2, (3, 7))
    batch, _ = _batch_against_singles(model, params, q0, 200, 20.0, 5)
    assert batch.groups == 3 and max(batch.clamped) > 0


def test_paper_scenario_is_unchanged_and_builds_the_closed_form():
    default = load_scenario()
    assert default.robot is None and default.robot_plant is None and default.n == 2
    data = {'name': 'x', 'duration': 1.0, 'dt': 0.001,
            'initial_state': {'position': [0.1, 0.0], 'velocity': [0.0, 0.0]},
            'reference': [{'offset': 0.0, 'sines': [{'amplitude': 1.0, 'frequency': 1.0}]}] * 2,
            'plant': {'payload_scale': 1.2}, 'model_error': 0.1}
    named, plain = scenario_from_dict(dict(data, robot={'name': 'paper_arm'})), \
        scenario_from_dict(data)
    assert named.reference.joints == plain.reference.joints
    assert named == plain.__class__(**{**plain.__dict__, 'reference': named.reference})
    plant, nominal = plant_and_model(scenario_from_dict(data))
    assert type(plant) is Plant and plant.position == (0.1, 0.0)
    assert isinstance(nominal, PaperArmModel)
    rho = NominalModel.from_params(ArmParameters(payload_scale=1.2), 0.1).rho
    assert nominal.rho == rho


def test_robot_scenarios_build_plant_and_nominal_model():
    sc = load_scenario(os.path.join(ROOT, 'config', 'scenarios', 'panda_default.yaml'))
    assert sc.n == 7 and sc.robot.name == 'panda' and sc.params is None
    assert sc.torque_limit == (87.0,) * 4 + (12.0,) * 3  # absent: the URDF's effort limits
    plant, nominal = plant_and_model(sc)
    assert isinstance(plant, RobotPlant) and plant.position == sc.position
    assert nominal.joint_names == plant.joint_names and nominal.n == 7
    q = np.array(sc.position)
    # the true arm carries the 1 kg payload the nominal model does not know
    assert sc.robot_plant.payload_mass == 1.0
    assert np.max(np.abs(plant.true_model.gravity(q) - nominal.gravity(q))) > 0.5
    edited = scenario_from_dict({**_panda_dict(), 'model_error': -0.2})
    _, low = plant_and_model(edited)
    assert np.max(np.abs(low.mass_matrix(q) - 0.8 * nominal.mass_matrix(q))) < 1e-12


def _panda_dict(**changes):
    data = {'name': 'p', 'duration': 1.0, 'dt': 0.001, 'robot': {'name': 'panda'},
            'initial_state': {'position': [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0],
                              'velocity': [0.0] * 7},
            'reference': [{'offset': 0.0, 'sines': []}] * 7,
            'plant': {'friction': 0.5}}
    data.update(changes)
    return data


@pytest.mark.parametrize('changes, words', [
    ({'reference': [{'offset': 0.0}] * 2}, 'reference: expected a list of 7 joint references'),
    ({'initial_state': {'position': [0.0] * 2, 'velocity': [0.0] * 7}},
     'initial_state.position: expected a list of 7 numbers'),
    ({'plant': {'payload_scale': 1.0}}, "plant: unknown keys ['payload_scale']"),
    ({'plant': {'friction': [0.1] * 6}}, 'plant.friction: expected a list of 7 numbers'),
    ({'plant': {'viscous': -1.0}}, 'plant.viscous: must be >= 0'),
    ({'plant': {'torque_limit': [1.0] * 7 + [2.0]}}, 'plant.torque_limit: expected a list of 7'),
    ({'plant': {'torque_limit': 0.0}}, 'plant.torque_limit: every entry must be > 0'),
    ({'plant': {'payload_com': [0.0, 0.1]}}, 'plant.payload_com: expected a list of 3'),
    ({'model_error': -1.0}, 'model_error: must be > -1'),
    ({'initial_state': {'position': [0.0] * 7, 'velocity': [0.0] * 7}},
     "initial_state.position[3]: 0.0 rad is outside panda_joint4's limits [-3.0718, -0.0698]"),
    ({'initial_state': {'position': [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0],
                        'velocity': [0.0] * 6 + [3.0]}},
     "initial_state.velocity[6]: 3.0 rad/s is beyond panda_joint7's velocity limit 2.61"),
    ({'robot': {'name': 'iiwa'}}, "robot: unknown robot 'iiwa'"),
    ({'robot': {'name': 'ur5', 'urdf': 'x.urdf'}}, 'robot: give exactly one of name'),
    ({'robot': {'urdf': 'nowhere/arm.urdf'}}, 'URDF file not found'),
    ({'robot': {'kind': 'ur5'}}, "robot: unknown keys ['kind']"),
])
def test_robot_scenario_errors_are_one_line(changes, words):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(_panda_dict(**changes))
    assert words in str(info.value) and '\n' not in str(info.value)


def test_relative_urdf_paths(tmp_path, monkeypatch):
    text = open(PAPER_URDF, encoding='utf-8').read()
    (tmp_path / 'my_arm.urdf').write_text(text)
    path = tmp_path / 'arm.yaml'
    path.write_text('name: mine\nduration: 1.0\ndt: 0.001\nrobot: {urdf: my_arm.urdf}\n'
                    'initial_state: {position: [0, 0], velocity: [0, 0]}\n'
                    'reference: [{offset: 0.0}, {offset: 0.0}]\n')
    monkeypatch.chdir('/')
    sc = load_scenario(str(path))
    assert sc.robot.urdf == str(tmp_path / 'my_arm.urdf') and sc.robot.name == 'paper_arm'
    shipped = scenario_from_dict({'name': 's', 'duration': 1.0, 'dt': 0.001,
                                  'robot': {'urdf': 'config/robots/paper_arm.urdf'},
                                  'initial_state': {'position': [0, 0], 'velocity': [0, 0]},
                                  'reference': [{'offset': 0.0}] * 2})
    assert shipped.robot.urdf == PAPER_URDF and shipped.torque_limit == (400.0, 200.0)


def test_n_joint_reference_keeps_the_two_joint_values():
    joints = [JointReference(0.2 * j, (Sine(0.5 + j, 1.0 + 0.3 * j, 0.1 * j),
                                       Sine(0.1, 3.0, 1.0))) for j in range(7)]
    seven = MultiSineReference(joints)
    pair = MultiSineReference(joints[:2])
    for t in (0.0, 0.37, 5.5, 9.999):
        per_joint = [j.sample(t) for j in joints]
        assert seven.sample(t) == tuple(tuple(p[k] for p in per_joint) for k in range(3))
        assert pair.sample(t) == tuple(tuple(p[k] for p in per_joint[:2]) for k in range(3))
    assert MultiSineReference.default().sample(0.5) == ((np.sin(0.5),) * 2, (np.cos(0.5),) * 2,
                                                        (-np.sin(0.5),) * 2)
    arrays = seven.sample_array(np.array([0.0, 0.37, 5.5]))
    assert [a.shape for a in arrays] == [(3, 7)] * 3
    assert arrays[1][1].tolist() == list(seven.sample(0.37)[1])
    with pytest.raises(ValueError, match='the arm has 6 joints, the reference has 7'):
        MultiSineReference(joints, 6)


def _reference_extremes(sc):
    t = np.arange(0.0, sc.duration + 1e-9, 0.002)
    q, dq, _ = sc.reference.sample_array(t)
    return q.min(axis=0), q.max(axis=0), np.abs(dq).max(axis=0)


@pytest.mark.parametrize('robot', ('ur5', 'panda'))
def test_shipped_scenarios_of_urdf_arms(robot):
    model = UrdfModel.load(robot)
    default = load_scenario(os.path.join(ROOT, 'config', 'scenarios', f'{robot}_default.yaml'))
    held_out = [load_scenario(p) for p in sorted(glob.glob(
        os.path.join(ROOT, 'test', 'data', f'unseen_{robot}', '*.yaml')))]
    assert len(held_out) >= 8 and len({s.name for s in held_out}) == len(held_out)
    span = model.position_upper - model.position_lower
    for sc in [default] + held_out:
        assert sc.robot.name == robot and sc.n == model.n
        low, high, speed = _reference_extremes(sc)
        assert np.all(low >= model.position_lower) and np.all(high <= model.position_upper)
        assert np.all(speed <= model.velocity_limit), sc.name
        assert np.all(np.array(sc.position) >= model.position_lower)
        assert np.all(np.array(sc.position) <= model.position_upper)
    low, high, speed = _reference_extremes(default)
    used = (high - low) / np.minimum(span, 2 * np.pi)
    assert np.all(used >= 0.4), used  # a good part of each joint's range
    assert np.all(speed <= 0.5 * model.velocity_limit + 1e-9)
    payloads = [s.robot_plant.payload_mass for s in held_out]
    assert min(payloads) == 0.0 and max(payloads) == RATED[robot]
    errors = [s.model_error for s in held_out]
    assert min(errors) == -0.2 and max(errors) == 0.2
    assert any(s.position != tuple(s.reference.sample(0.0)[0]) for s in held_out)
    fast = max(held_out, key=lambda s: np.max(_reference_extremes(s)[2] / model.velocity_limit))
    assert np.max(_reference_extremes(fast)[2] / model.velocity_limit) >= 0.7


def test_shipped_urdf_scenarios_are_reproduced_by_their_command(tmp_path):
    """``python -m nnftsmc_ros.arm.robot_scenarios`` writes exactly the shipped files."""
    from nnftsmc_ros.arm.robot_scenarios import main
    assert main(['--out', str(tmp_path)]) == 0
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob('*.yaml'))
    assert len(written) == 22
    for rel in written:
        assert (tmp_path / rel).read_bytes() == open(os.path.join(ROOT, rel), 'rb').read(), rel
    (tmp_path / written[0]).write_text('name: changed\n')
    assert main(['--out', str(tmp_path), '--check']) == 1


def test_paper_plant_has_the_n_joint_surface():
    plant = Plant(ArmParameters(), dt=0.001, torque_limit=(400.0, 200.0))
    applied, hit = plant.clamp_joints([500.0, -10.0])
    assert applied.tolist() == [400.0, -10.0] and hit.tolist() == [True, False]
    assert plant.n == 2 and plant.joint_names == ('joint1', 'joint2')
    twin = Plant(ArmParameters(), dt=0.001, torque_limit=(400.0, 200.0))
    assert plant.step_joints([500.0, -10.0]) == twin.step(500.0, -10.0) == (400.0, -10.0)
    assert plant.x == twin.x


def test_robot_plant_state_can_be_undone():
    plant = RobotPlant(UrdfModel.load('ur5'), dt=0.001)
    plant.reset([0.1] * 6, [0.2] * 6)
    saved = plant.x
    assert saved == (0.1,) * 6 + (0.2,) * 6
    plant.step_joints([1.0] * 6)
    assert plant.x != saved
    plant.x = saved
    assert plant.position == (0.1,) * 6 and plant.velocity == (0.2,) * 6
    with pytest.raises(RobotModelError, match='state: expected 12 values'):
        plant.x = saved[:4]


def test_batch_plant_groups_arms_of_one_model_into_batched_aba():
    model = UrdfModel.load('ur5')
    light = RobotPlantParameters(payload_mass=1.0, disturbance_amplitude=1.0)
    heavy = RobotPlantParameters(payload_mass=4.0, friction=[0.5] * 6)
    params = [light, heavy, light, light, heavy, RobotPlantParameters()]
    q0 = np.random.default_rng(7).uniform(-1.0, 1.0, (6, 6))
    batch, _ = _batch_against_singles(model, params, q0, 300, 60.0, 7)
    assert batch.groups == 3
    assert np.max(np.abs(batch.state[0] - batch.state[1])) > 1e-3  # the arms differ
    one = BatchRobotPlant(model, [light] * 4, dt=0.001)
    assert one.groups == 1
    one.reset(np.tile(q0[0], (4, 1)), np.zeros((4, 6)))
    one.step(np.zeros((4, 6)))
    assert np.max(np.abs(one.state - one.state[0])) == 0.0


def test_batch_plant_with_continuous_joints():
    model = UrdfModel.load('kinova')
    params = [RobotPlantParameters(payload_mass=0.5)] * 3 + [RobotPlantParameters()]
    q0 = model.neutral() + np.random.default_rng(9).uniform(-0.5, 0.5, (4, 6))
    batch, _ = _batch_against_singles(model, params, q0, 100, 10.0, 9)
    assert batch.groups == 2
