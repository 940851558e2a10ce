"""The six laws for n joints (issue 22): 2, 6, 7 joints, per-joint gains, the paper arm kept."""

from nnftsmc_ros.arm.dynamics import ArmParameters, NominalModel
from nnftsmc_ros.arm.robot_model import PaperArmModel
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import (
    LAW_NAMES, make_law, nnftsmc_arrays, nnftsmc_kernel, SIGNAL_NAMES, signal_names,
    validate_gains)
from nnftsmc_ros.control.simulate import (build_law, build_plant, CSV_HEADER, csv_header,
                                          run_episode)
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, CompensatorDesign,
                                              default_checkpoint_path, load_checkpoint,
                                              load_compensator)
from nnftsmc_ros.package_files import find_shipped_file
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _design(n, a_max=50.0):
    """Return the default compensator design with one bound a_max (N m) per joint, n joints."""
    return CompensatorDesign(a_max=(a_max,) * n, kv=(a_max,) * n)


def _scenario(name):
    return load_scenario(find_shipped_file('config', 'scenarios', f'{name}_default.yaml'))


@pytest.fixture(scope='module')
def paper():
    return load_scenario()


@pytest.fixture(scope='module', params=['ur5', 'panda'])
def urdf_scenario(request):
    return _scenario(request.param)


def _pair_of_laws(scenario, name):
    """Return the law twice: the closed-form fast path, the RobotModel path (M @ v + bias)."""
    def comp():
        if name != 'ddpg_nnftsmc':
            return None
        return Compensator(load_checkpoint(default_checkpoint_path())[0])
    fast = build_law(scenario, name, compensator=comp())
    model = PaperArmModel(scenario.params, scenario.model_error)
    slow = make_law(name, model, scenario.dt, compensator=comp(),
                    torque_limit=scenario.torque_limit)
    return fast, slow


@pytest.mark.parametrize('name', LAW_NAMES)
def test_paper_arm_generic_path_gives_the_same_torque(paper, name):
    """
    Give the closed-form path's torque through the RobotModel interface, to 1e-9.

    On the same states, tick by tick (1 s of the fast path's run), the n-joint path through
    the RobotModel interface gives the closed-form path's torque to rounding.
    """
    fast, slow = _pair_of_laws(paper, name)
    assert fast.n == slow.n == 2
    plant = build_plant(paper)
    for k in range(1000):
        t = k * paper.dt
        ref = paper.reference.sample(t)
        q, dq = plant.position, plant.velocity
        a = fast.compute(t, q, dq, *ref)
        b = slow.compute(t, q, dq, *ref)
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(slow.s, fast.s, rtol=1e-9, atol=1e-12)
        applied = plant.step_joints(a)
        for law in (fast, slow):
            if hasattr(law, 'set_applied'):
                law.set_applied(*applied)


@pytest.mark.parametrize('name', LAW_NAMES)
def test_paper_arm_generic_path_metrics(paper, name):
    """
    Keep E_s, E_v, TV of the paper arm on the RobotModel path (closed loop, 3 s).

    E_s, E_v and TV of both paths are equal to 4 significant digits, except
    NNFTSMC's: its hard chattering (sgn(s), TV ~ 3e4 N m/s) amplifies the last-bit
    difference of M v + bias into another chatter sequence: TV measured 0.8 % apart over
    3 s, 0.2 % over 10 s (doc/n_joints.md), so the paper arm keeps the closed form (bit
    for bit) and NNFTSMC is held to 1 % here.
    """
    fast, slow = _pair_of_laws(paper, name)
    ma = run_episode(paper, fast, steps=3000).metrics()
    mb = run_episode(paper, slow, steps=3000).metrics()
    for key in ('rms_position', 'rms_velocity', 'torque_tv_per_s'):
        if name == 'nnftsmc':
            np.testing.assert_allclose(mb[key], ma[key], rtol=1e-2)
        else:
            assert [f'{v:.4g}' for v in ma[key]] == [f'{v:.4g}' for v in mb[key]], key


@pytest.mark.parametrize('name', LAW_NAMES)
def test_every_law_on_six_and_seven_joints_is_finite_and_tracks(urdf_scenario, name):
    """UR5 (6) and Panda (7), default gains, 1 s: finite, no divergence, |e1| shrinking."""
    sc = urdf_scenario
    comp = None
    if name == 'ddpg_nnftsmc':  # the arm's shipped actors (issue 22), one per joint
        comp = load_compensator(default_checkpoint_path(sc.robot.name), robot=sc.robot.name)
    law = build_law(sc, name, compensator=comp)
    assert law.n == sc.n and len(law.s) == sc.n
    ep = run_episode(sc, law, steps=1000)
    assert ep.diverged_at is None and ep.q.shape == (1000, sc.n)
    assert np.all(np.isfinite(ep.tau)) and np.all(np.isfinite(ep.s))
    err = np.abs(ep.q - ep.qd)
    assert err[-200:].max() < 0.5  # rad, every joint stays on the reference
    m = ep.metrics()
    assert len(m['rms_position']) == len(m['torque_tv_per_s']) == sc.n


def test_per_joint_gains_number_or_list(paper):
    """A list of n equal values is the number itself, bit for bit; lists differ per joint."""
    one = build_law(paper, 'nnftsmc', {'kd': 120.0})
    two = build_law(paper, 'nnftsmc', {'kd': [120.0, 120.0]})
    mixed = build_law(paper, 'nnftsmc', {'kd': [120.0, 60.0]})
    args = (0.0, (0.1, -0.2), (0.3, 0.1), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    t1, t2, t3 = one.compute(*args), two.compute(*args), mixed.compute(*args)
    assert t1 == t2 and t1 != t3
    assert two.gains['kd'] == [120.0, 120.0]
    # The per-joint bounds hold per joint and name the joint.
    with pytest.raises(ValueError, match=r'nnftsmc\.kd\[1\] = 2000 is outside'):
        validate_gains('nnftsmc', {'kd': [100.0, 2000.0]})
    with pytest.raises(ValueError, match=r'eta\[0\]'):
        validate_gains('nnftsmc', {'eta': [2.5, 1.5]})
    with pytest.raises(ValueError, match='joint 2'):
        validate_gains('nnftsmc', {'Lambda': [2.0, 200.0], 'epsilon': 100.0})
    with pytest.raises(ValueError, match='one number for all joints'):
        validate_gains('rbf_smc', {'nodes': [7, 7]})


def test_wrong_length_gain_lists_give_one_line_errors(urdf_scenario, paper):
    """A list whose length is not n: one line naming the gain and n."""
    n = urdf_scenario.n
    with pytest.raises(ValueError) as info:
        build_law(urdf_scenario, 'nnftsmc', {'kd': [100.0, 100.0]})
    msg = str(info.value)
    assert '\n' not in msg and 'nnftsmc.kd' in msg and f'list of {n}' in msg
    # The paper arm's own defaults are per joint (tde kv, a_max): 2 entries are 2 joints.
    with pytest.raises(ValueError, match='list of 2'):
        build_law(paper, 'tde_nnftsmc', {'kv': [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match='list of 2'):
        validate_gains('tde_nnftsmc', n=2, gains={'a_max': [1.0]})
    with pytest.raises(ValueError, match='torque_limit'):
        make_law('nnftsmc', NominalModel.from_params(ArmParameters()), 0.001,
                 torque_limit=[1.0, 2.0, 3.0])


def test_nnftsmc_arrays_batched_equals_single_arm(paper):
    """The array kernel over (K, n) arms equals the closed-form per-arm kernel."""
    rng = np.random.default_rng(3)
    nominal = NominalModel.from_params(ArmParameters())
    model = PaperArmModel()
    g = validate_gains('nnftsmc')
    k = 16
    q, dq = rng.normal(0, 1, (k, 2)), rng.normal(0, 1, (k, 2))
    e1, e2, dd = rng.normal(0, .1, (k, 2)), rng.normal(0, .5, (k, 2)), rng.normal(0, 1, (k, 2))
    mass = np.stack([model.mass_matrix(x) for x in q])
    bias = np.stack([model.bias(x, v) for x, v in zip(q, dq)])
    tau, s = nnftsmc_arrays(g, mass, bias, e1, e2, dd)
    for i in range(k):
        t1, t2, s1, s2 = nnftsmc_kernel(g, nominal, q[i, 1], dq[i, 0], dq[i, 1], e1[i, 0],
                                        e1[i, 1], e2[i, 0], e2[i, 1], dd[i, 0], dd[i, 1])
        np.testing.assert_allclose(tau[i], (t1, t2), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(s[i], (s1, s2), rtol=1e-12)


def test_signal_and_csv_names_for_n_joints():
    """Keep the paper arm's layouts for 2 joints; n joints: 10 (signals) / 5 (CSV) blocks."""
    assert signal_names(2) == SIGNAL_NAMES
    assert SIGNAL_NAMES[:4] == ('q1', 'q2', 'dq1', 'dq2') and SIGNAL_NAMES[-1] == 'tau_base2'
    assert SIGNAL_NAMES[10:12] == ('e1_1', 'e1_2')
    names = signal_names(7)
    assert len(names) == 70 and names[6] == 'q7' and names[-1] == 'tau_base7'
    assert csv_header(2) == CSV_HEADER == ('t', 'q1', 'q2', 'dq1', 'dq2', 'tau1', 'tau2',
                                           'qd1', 'qd2', 'dqd1', 'dqd2')
    assert len(csv_header(6)) == 31


def test_checkpoint_layout_kept_and_n_joint_weights_round_trip():
    """The shipped checkpoint re-serialises bit for bit; 6-joint weights survive the flat form."""
    path = default_checkpoint_path()
    weights, _ = load_checkpoint(path)
    with np.load(path) as f:
        stored = f['data']
    data, _ = weights.to_flat()
    assert weights.n_joints == 2 and np.array_equal(data, stored)
    six = ActorWeights.random(_design(6), n_joints=6, seed=2)
    data, dims = six.to_flat()
    back = ActorWeights.from_flat(data, dims, n_joints=6)
    assert back.n_joints == 6 and np.array_equal(back.to_flat()[0], data)
    with pytest.raises(ValueError, match='expected 2 joints, header says 6'):
        ActorWeights.from_flat(data, dims)


def test_compensator_for_n_joints_matches_per_joint_features(urdf_scenario):
    """One actor per joint: the features are each joint's (e1, e2, s, d_hat, a_prev)."""
    sc = urdf_scenario
    n = sc.n
    comp = Compensator(ActorWeights.random(_design(n), n_joints=n, seed=4))
    law = build_law(sc, 'ddpg_nnftsmc', compensator=comp)
    seen = []
    inner = comp.__call__

    class Spy:
        n_joints = n

        def reset(self):
            comp.reset()

        def __call__(self, x):
            seen.append(np.array(x))
            return inner(x)
    law.set_compensator(Spy())
    ep = run_episode(sc, law, steps=50)
    assert ep.diverged_at is None and len(seen) == 50
    names = signal_names(n)
    x = dict(zip(names, seen[-1]))
    raw = comp.last_raw.reshape(n, 5)
    for j in range(n):
        assert raw[j, 0] == x[f'e1_{j + 1}'] and raw[j, 2] == x[f's{j + 1}']
    with pytest.raises(ValueError, match='actors'):
        law.set_compensator(Compensator(ActorWeights.random(n_joints=2)))


def test_rbf_network_has_five_n_inputs(urdf_scenario):
    law = build_law(urdf_scenario, 'rbf_smc')
    n = urdf_scenario.n
    assert law.centers.shape == (7, 5 * n) and law.W.shape == (7, n)


def test_controller_step_refuses_a_gain_list_of_the_wrong_length(paper):
    """A run-time change with a list of 3 on the paper arm is refused whole, nothing changes."""
    from nnftsmc_ros.control.parameters import check_start, gain_parameters, PARAMETERS
    from nnftsmc_ros.control.step import ControllerStep
    values = {name: spec.default for name, spec in PARAMETERS.items()}
    values.update(gain_parameters())
    _, gains = check_start(values)
    step = ControllerStep(paper, 'nnftsmc', gains)
    ok, reason, _ = step.change({'nnftsmc.kd': [100.0, 90.0, 80.0]})
    assert not ok and 'list of 2' in reason and '\n' not in reason
    assert step.law.gains['kd'] == 160.0
    ok, reason, _ = step.change({'tsmc.kd': [100.0, 90.0, 80.0]})  # not the running law
    assert not ok and 'tsmc.kd' in reason
    ok, _, _ = step.change({'nnftsmc.kd': [100.0, 90.0]})
    assert ok and step.law.gains['kd'] == [100.0, 90.0]
