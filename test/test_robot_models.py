"""Robot models (issue 22): pinocchio's identities, the paper arm's URDF, limits, bad models."""

import os

from nnftsmc_ros.arm.dynamics import ArmParameters, NominalModel
from nnftsmc_ros.arm.robot_model import PaperArmModel, per_joint, RobotModelError
from nnftsmc_ros.arm.urdf_model import UrdfModel
from nnftsmc_ros.package_files import find_shipped_file
import numpy as np
import pytest

pytestmark = pytest.mark.unit

PAPER_URDF = find_shipped_file('config', 'robots', 'paper_arm.urdf')
ARMS = ('ur5', 'panda', 'kinova', PAPER_URDF)


def _random_state(model, rng, speed=2.0):
    lo = np.maximum(model.position_lower, -np.pi)
    hi = np.minimum(model.position_upper, np.pi)
    return rng.uniform(lo, hi), rng.uniform(-speed, speed, model.n)


@pytest.mark.parametrize('robot', ARMS)
def test_rnea_of_aba_gives_the_torque_back(robot):
    model = UrdfModel.load(robot)
    rng = np.random.default_rng(1)
    for _ in range(50):
        q, dq = _random_state(model, rng)
        tau = rng.uniform(-1.0, 1.0, model.n) * np.minimum(model.effort_limit, 100.0)
        ddq = model.forward_dynamics(q, dq, tau)
        assert np.max(np.abs(model.inverse_dynamics(q, dq, ddq) - tau)) < 1e-9
        # and the decomposition M ddq + C dq + G of the interface gives it too
        back = model.mass_matrix(q) @ ddq + model.coriolis(q, dq) + model.gravity(q)
        assert np.max(np.abs(back - tau)) < 1e-9
        assert np.max(np.abs(model.bias(q, dq) - model.coriolis(q, dq)
                             - model.gravity(q))) < 1e-12


def test_paper_arm_urdf_matches_eq_28_to_30():
    urdf = UrdfModel.load(PAPER_URDF)
    paper = PaperArmModel()
    nominal = NominalModel.from_params(ArmParameters())
    rng = np.random.default_rng(2)
    for _ in range(200):
        q, dq = rng.uniform(-4.0, 4.0, 2), rng.uniform(-3.0, 3.0, 2)
        assert np.max(np.abs(urdf.mass_matrix(q) - paper.mass_matrix(q))) < 1e-12
        assert np.max(np.abs(urdf.coriolis(q, dq) - paper.coriolis(q, dq))) < 1e-12
        # the closed form of the interface is the controllers' nominal model, unchanged
        m11, m12, m22, c1, c2 = nominal.terms(q[1], dq[0], dq[1])
        assert paper.mass_matrix(q).tolist() == [[m11, m12], [m12, m22]]
        assert paper.coriolis(q, dq).tolist() == [c1, c2]
        # link 1's centre of mass at -0.25 m reproduces eq. 30 too
        assert np.max(np.abs(urdf.gravity(q) - paper.gravity(q))) < 1e-12
    for name, (rot, pos) in paper.link_poses([0.3, -0.8]).items():
        rot_u, pos_u = urdf.link_poses([0.3, -0.8])[name]
        assert np.max(np.abs(rot - rot_u)) < 1e-12 and np.max(np.abs(pos - pos_u)) < 1e-12


def test_eq_30_gravity_is_not_first_principles():
    """With link 1's geometric centre of mass (0.5 m) joint 1 carries 63.765 N m at q = 0."""
    import pinocchio as pin
    urdf = UrdfModel.load(PAPER_URDF)
    assert urdf.gravity([0.0, 0.0]) == pytest.approx([56.4075, 29.43], abs=1e-12)
    assert PaperArmModel().gravity([0.0, 0.0]) == pytest.approx([56.4075, 29.43], abs=1e-12)
    geometric = urdf.model.copy()
    geometric.inertias[1] = pin.Inertia(1.0, np.array([0.5, 0.0, 0.0]),
                                        np.diag([1.0, 1.0, 1.0]) / 12.0)
    data = geometric.createData()
    g = pin.computeGeneralizedGravity(geometric, data, np.zeros(2))
    assert g == pytest.approx([(0.5 + 3.0 + 3.0) * 9.81, 29.43], abs=1e-12)
    assert g[0] - 56.4075 == pytest.approx(7.3575, abs=1e-12)
    # M is the same either way (Izz + m x^2 = 1/3 kg m^2)
    assert np.max(np.abs(pin.crba(geometric, data, np.array([0.2, 0.7]))
                         - urdf.mass_matrix([0.2, 0.7]))) < 1e-12


def test_payload_on_the_paper_urdf_is_the_papers_payload_scale():
    scale = 1.7
    urdf = UrdfModel.load(PAPER_URDF).perturbed(
        payload_mass=3.0 * (scale - 1.0), payload_com=(1.0, 0.0, 0.0),
        payload_inertia=[0.4 * (scale - 1.0)] * 3)
    paper = PaperArmModel(ArmParameters(payload_scale=scale))
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, dq = rng.uniform(-4.0, 4.0, 2), rng.uniform(-3.0, 3.0, 2)
        assert np.max(np.abs(urdf.mass_matrix(q) - paper.mass_matrix(q))) < 1e-12
        assert np.max(np.abs(urdf.coriolis(q, dq) - paper.coriolis(q, dq))) < 1e-12
        assert np.max(np.abs(urdf.gravity(q) - paper.gravity(q))) < 1e-12


@pytest.mark.parametrize('robot', ('ur5', 'panda'))
def test_payload_changes_gravity_by_its_potential_gradient(robot):
    """The gravity change is d/dq (m g z) of the payload point, z from kinematics alone."""
    model = UrdfModel.load(robot)
    last = model.link_names[[model.model.frames[f].parentJoint
                             for f in model._body_frames].index(model.n)]
    mass, com = 2.0, np.array([0.02, -0.01, 0.08])
    heavy = model.perturbed(mass, com, (0.001, 0.002, 0.003))

    def height(q):
        rot, pos = model.link_poses(q)[last]
        return (pos + rot @ com)[2]

    rng = np.random.default_rng(4)
    for _ in range(10):
        q, _ = _random_state(model, rng)
        h = 1e-6
        grad = np.array([(height(q + h * e) - height(q - h * e)) / (2 * h)
                         for e in np.eye(model.n)])
        expected = mass * 9.81 * grad
        assert np.max(np.abs(heavy.gravity(q) - model.gravity(q) - expected)) < 1e-6
    assert np.max(np.abs(heavy.gravity(q) - model.gravity(q))) > 0.1  # it does change


def test_inertia_error_scales_m_and_g():
    model = UrdfModel.load('panda')
    q, dq = np.linspace(-1.0, 1.0, 7), np.linspace(0.5, -0.5, 7)
    bigger = model.perturbed(inertia_error=0.2)
    assert np.max(np.abs(bigger.mass_matrix(q) - 1.2 * model.mass_matrix(q))) < 1e-12
    assert np.max(np.abs(bigger.bias(q, dq) - 1.2 * model.bias(q, dq))) < 1e-12
    assert model.perturbed().mass_matrix(q).tolist() == model.mass_matrix(q).tolist()


def test_limits_read_from_the_urdf():
    ur5 = UrdfModel.load('ur5')
    assert ur5.n == 6 and ur5.joint_names == (
        'shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
        'wrist_2_joint', 'wrist_3_joint')
    assert ur5.effort_limit.tolist() == [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
    assert ur5.velocity_limit.tolist() == [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]
    assert ur5.position_upper[2] == pytest.approx(np.pi)
    assert ur5.position_upper[0] == pytest.approx(2 * np.pi)
    panda = UrdfModel.load('panda')
    assert panda.n == 7 and panda.joint_names == tuple(f'panda_joint{j}' for j in range(1, 8))
    assert panda.effort_limit.tolist() == [87.0] * 4 + [12.0] * 3
    assert panda.velocity_limit.tolist() == [2.175] * 4 + [2.61] * 3
    assert panda.position_lower.tolist() == [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973,
                                             -0.0175, -2.8973]
    assert panda.position_upper[3] == -0.0698 and panda.position_upper[5] == 3.7525
    assert panda.damping.tolist() == [0.003] * 7  # <dynamics damping> of the URDF
    paper = UrdfModel.load(PAPER_URDF)
    assert paper.joint_names == PaperArmModel().joint_names == ('joint1', 'joint2')
    assert paper.effort_limit.tolist() == PaperArmModel().effort_limit.tolist() == [400, 200]
    assert paper.friction.tolist() == [2.0, 2.0]  # eq. 31's f


def test_shipped_meshes_exist():
    for robot in ('ur5', 'panda'):
        model = UrdfModel.load(robot, require_meshes=True)
        assert model.mesh_files() and all(os.path.isfile(p) for _, _, p in model.mesh_files())


LINK = ('<link name="{name}"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" '
        'ixy="0" ixz="0" iyz="0"/></inertial>{visual}</link>')
JOINT = ('<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
         '<axis xyz="0 0 1"/>{limit}</joint>')
LIMIT = '<limit lower="-1" upper="1" effort="{effort}" velocity="1"/>'


def _urdf(tmp_path, joints, visual='', links=None):
    names = links or sorted({j[2] for j in joints} | {j[3] for j in joints})
    body = ''.join(LINK.format(name=n, visual=visual if n != 'base' else '') for n in names)
    for name, kind, parent, child, limit in joints:
        body += JOINT.format(name=name, kind=kind, parent=parent, child=child, limit=limit)
    path = tmp_path / 'arm.urdf'
    path.write_text(f'<robot name="arm">{body}</robot>')
    return str(path)


def _refused(path, words, **kwargs):
    with pytest.raises(RobotModelError) as info:
        UrdfModel.load(path, **kwargs)
    text = str(info.value)
    assert '\n' not in text
    for word in words:
        assert word in text, text
    return text


def test_bad_models_are_refused_with_one_line(tmp_path):
    ok = LIMIT.format(effort=10)
    _refused(str(tmp_path / 'none.urdf'), ['not found'])
    (tmp_path / 'bad.urdf').write_text('<robot name="x"><link name="a">')
    _refused(str(tmp_path / 'bad.urdf'), ['not an XML file'])
    (tmp_path / 'sdf.urdf').write_text('<sdf/>')
    _refused(str(tmp_path / 'sdf.urdf'), ['not a URDF', '<sdf>'])
    _refused(_urdf(tmp_path, [('j1', 'floating', 'base', 'l1', '')]),
             ['floating base', 'j1'])
    wheel = UrdfModel.load(_urdf(tmp_path, [('j1', 'revolute', 'base', 'l1', ok),
                                            ('j2', 'continuous', 'l1', 'l2', '')]))
    assert wheel.continuous == (1,) and wheel.position_upper.tolist() == [1.0, np.inf]
    _refused(_urdf(tmp_path, [('j1', 'revolute', 'base', 'l1', '')]), ['j1', 'no <limit>'])
    _refused(_urdf(tmp_path, [('j1', 'planar', 'base', 'l1', '')]),
             ['j1', 'JointModelPlanar', 'only revolute, continuous and prismatic'])
    _refused(_urdf(tmp_path, [('j1', 'revolute', 'base', 'l1', ok),
                              ('j2', 'revolute', 'base', 'l2', ok)]),
             ['not a serial chain', 'j2'])
    _refused(_urdf(tmp_path, [('j1', 'fixed', 'base', 'l1', '')]), ['no movable joint'])
    _refused(_urdf(tmp_path, [('j1', 'revolute', 'base', 'l1', LIMIT.format(effort=0))]),
             ['j1', 'effort limit 0'])
    one = open(_urdf(tmp_path, [('j1', 'revolute', 'base', 'l1', ok)]), encoding='utf-8').read()
    (tmp_path / 'neg.urdf').write_text(one.replace('value="1"', 'value="-1"'))
    _refused(str(tmp_path / 'neg.urdf'), ['links moved by joint j1 have mass -1'])
    (tmp_path / 'axis.urdf').write_text(one.replace('0 0 1', '0 0 0'))
    _refused(str(tmp_path / 'axis.urdf'), ['M(q) is not positive definite'])
    mesh = '<visual><geometry><mesh filename="meshes/missing.stl"/></geometry></visual>'
    path = _urdf(tmp_path, [('j1', 'revolute', 'base', 'l1', ok)], visual=mesh)
    _refused(path, ['mesh meshes/missing.stl', 'link l1', 'not found'], require_meshes=True)
    assert UrdfModel.load(path).n == 1  # dynamics do not need the mesh
    with pytest.raises(RobotModelError, match='unknown robot'):
        UrdfModel.load('iiwa')


def test_lists_of_the_wrong_length_are_refused():
    panda = UrdfModel.load('panda')
    with pytest.raises(RobotModelError, match='expected 7 values'):
        panda.joint_vector([0.0] * 6, 'torque')
    with pytest.raises(RobotModelError, match=r'inertia_error: expected one number or a list '
                                              r'of 7 numbers \(one per joint\), got 2'):
        panda.perturbed(inertia_error=[0.1, 0.2])
    assert per_joint(2.5, 3, 'kd').tolist() == [2.5, 2.5, 2.5]
    assert per_joint([1, 2, 3], 3, 'kd').tolist() == [1.0, 2.0, 3.0]
    for bad, words in (([1.0, float('nan')], 'kd[1]: must be finite'),
                       ([1.0, True], 'kd[1]: expected a number'),
                       ([1.0, -1.0], 'kd[1]: must be > 0')):
        with pytest.raises(RobotModelError, match=words.replace('[', r'\[').replace(']', r'\]')):
            per_joint(bad, 2, 'kd', positive=True)


def test_paper_model_forward_dynamics_is_eq_1_without_friction():
    from nnftsmc_ros.arm.dynamics import PlantModel
    plant = PlantModel(ArmParameters(friction=0.0, disturbance_amplitude=0.0))
    paper = PaperArmModel()
    assert not paper.bias_includes_gravity and UrdfModel.load('ur5').bias_includes_gravity
    q, dq, tau = np.array([0.3, -0.7]), np.array([1.1, -0.4]), np.array([5.0, 2.0])
    assert paper.forward_dynamics(q, dq, tau).tolist() == list(
        plant.acceleration(*q, *dq, *tau))
    assert paper.bias(q, dq).tolist() == paper.coriolis(q, dq).tolist()  # gravity stays in D
    assert np.max(np.abs(paper.inverse_dynamics(q, dq, paper.forward_dynamics(q, dq, tau))
                         - tau)) < 1e-12


def test_computed_torque_is_m_v_plus_bias():
    rng = np.random.default_rng(6)
    for model in (UrdfModel.load('panda'), PaperArmModel(ArmParameters(payload_scale=1.3), 0.1)):
        q, dq = _random_state(model, rng)
        v = rng.uniform(-3.0, 3.0, model.n)
        expected = model.mass_matrix(q) @ v + model.bias(q, dq)
        assert np.max(np.abs(model.computed_torque(q, dq, v) - expected)) < 1e-10


def test_continuous_joints_take_angles(tmp_path):
    """Kinova's three continuous joints ((cos, sin) in pinocchio) equal revolute ones."""
    from nnftsmc_ros.arm.urdf_model import robot_urdf_path
    kinova = UrdfModel.load('kinova')
    assert kinova.n == 6 and kinova.model.nq == 9 and kinova.continuous == (0, 3, 5)
    assert kinova.position_lower[[0, 3, 5]].tolist() == [-np.inf] * 3
    assert kinova.position_lower[1] == pytest.approx(0.820304748437)
    assert kinova.effort_limit.tolist() == [40.0, 80.0, 40.0, 20.0, 20.0, 20.0]
    text = open(robot_urdf_path('kinova')[0], encoding='utf-8').read()
    (tmp_path / 'revolute.urdf').write_text(text.replace('type="continuous"', 'type="revolute"'))
    revolute = UrdfModel.load(str(tmp_path / 'revolute.urdf'))
    assert revolute.continuous == () and revolute.model.nq == 6
    rng = np.random.default_rng(8)
    for _ in range(50):
        q, dq = rng.uniform(-6.0, 6.0, 6), rng.uniform(-2.0, 2.0, 6)
        tau = rng.uniform(-10.0, 10.0, 6)
        for name in ('mass_matrix', 'gravity'):
            assert np.max(np.abs(getattr(kinova, name)(q) - getattr(revolute, name)(q))) < 1e-12
        assert np.max(np.abs(kinova.bias(q, dq) - revolute.bias(q, dq))) < 1e-12
        assert np.max(np.abs(kinova.forward_dynamics(q, dq, tau)
                             - revolute.forward_dynamics(q, dq, tau))) < 1e-9
        poses, poses_r = kinova.link_poses(q), revolute.link_poses(q)
        assert all(np.max(np.abs(poses[k][1] - poses_r[k][1])) < 1e-12 for k in poses)
    both = kinova.pin_q(np.array([[0.5, 1.0, 1.0, np.pi, 2.0, -0.5]] * 2))
    assert both.shape == (2, 9) and both[0, :2] == pytest.approx([np.cos(0.5), np.sin(0.5)])


def test_robot_info_command(capsys, tmp_path):
    from nnftsmc_ros.arm.urdf_model import main
    assert main(['ur5']) == 0
    out = capsys.readouterr().out
    assert 'ur5: 6 joints' in out and 'wrist_3_joint' in out and '150' in out
    (tmp_path / 'bad.urdf').write_text('<robot')
    assert main([str(tmp_path / 'bad.urdf')]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('refused: ') and 'not an XML file' in err[-1]
