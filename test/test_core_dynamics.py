"""Plant tests: eq. 28-33 against properties and hand-solved cases."""

import math

from nnftsmc_ros.arm.dynamics import (
    ArmParameters, ARRAY_OPS, BatchPlant, coriolis_dq, gravity, mass_matrix, NominalModel,
    Plant, PlantModel, rk4_step)
import numpy as np
import pytest

pytestmark = pytest.mark.unit

RNG = np.random.default_rng(0)


def test_rho_from_table2():
    rho = ArmParameters().rho()
    assert rho == pytest.approx((101.0 / 15.0, 3.4, 3.0, 0.0))


def test_payload_scale_scales_end_effector():
    rho = ArmParameters(payload_scale=2.0).rho()
    # me and Ie doubled: rho2 = 2 (0.4 + 3) = 6.8, rho3 = 6, rho1 = 1/12 + 0.25 + 0.8 + 12.
    assert rho == pytest.approx((1.0 / 12.0 + 0.25 + 0.8 + 12.0, 6.8, 6.0, 0.0))


@pytest.mark.parametrize('bad', [{'m1': 0.0}, {'payload_scale': -1.0}, {'friction': -2.0},
                                 {'e2': float('nan')}])
def test_bad_parameters_rejected(bad):
    with pytest.raises(ValueError):
        ArmParameters(**bad)


def test_mass_matrix_symmetric_positive_definite():
    for delta in (0.0, 0.7):
        rho = ArmParameters(delta_e=delta).rho()
        for q2 in RNG.uniform(-math.pi, math.pi, 200):
            m11, m12, m22 = mass_matrix(rho, math.cos(q2), math.sin(q2))
            M = np.array([[m11, m12], [m12, m22]])
            assert np.all(np.linalg.eigvalsh(M) > 0.0)


def _M(rho, q2):
    m11, m12, m22 = mass_matrix(rho, math.cos(q2), math.sin(q2))
    return np.array([[m11, m12], [m12, m22]])


def test_coriolis_equals_christoffel_form_of_M():
    """C(q, dq) dq_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) dq_j dq_k, M by differences."""
    rho = ArmParameters(delta_e=0.3).rho()
    h = 1e-6
    for _ in range(50):
        q2 = RNG.uniform(-3, 3)
        dq = RNG.uniform(-3, 3, 2)
        dM = [np.zeros((2, 2)), (_M(rho, q2 + h) - _M(rho, q2 - h)) / (2 * h)]  # d/dq1 = 0
        c = np.zeros(2)
        for i in range(2):
            for j in range(2):
                for k in range(2):
                    c[i] += (dM[k][i, j] - 0.5 * dM[i][j, k]) * dq[j] * dq[k]
        got = coriolis_dq(rho, math.cos(q2), math.sin(q2), dq[0], dq[1])
        assert np.allclose(got, c, atol=1e-6)


def test_gravity_at_hand_solved_poses():
    p = ArmParameters()
    rho = p.rho()
    g = 9.81
    # q = 0: both links horizontal: g1 = (rho3 + rho1 - rho2 + e1) g = (3 + 101/15 - 3.4 - 7/12) g.
    g1, g2 = gravity(rho, p.e1, p.e2, 1.0, 1.0, 0.0)
    assert g1 == pytest.approx((3.0 + 101.0 / 15.0 - 3.4 - 7.0 / 12.0) * g)
    assert g1 == pytest.approx(2.75 * g + 3.0 * g)
    assert g2 == pytest.approx(3.0 * g)
    # q = (pi/2, 0): arm pointing up, no gravity torque.
    q1, q2 = math.pi / 2, 0.0
    g1, g2 = gravity(rho, p.e1, p.e2, math.cos(q1), math.cos(q1 + q2), math.sin(q1 + q2))
    assert g1 == pytest.approx(0.0, abs=1e-12) and g2 == pytest.approx(0.0, abs=1e-12)
    # q = (0, pi/2): link 2 vertical: only link 1's term, 2.75 g on joint 1.
    q1, q2 = 0.0, math.pi / 2
    g1, g2 = gravity(rho, p.e1, p.e2, math.cos(q1), math.cos(q1 + q2), math.sin(q1 + q2))
    assert g1 == pytest.approx(2.75 * g) and g2 == pytest.approx(0.0, abs=1e-12)


def test_energy_conserved_without_torque_friction_disturbance():
    p = ArmParameters(friction=0.0, disturbance_amplitude=0.0)
    model = PlantModel(p)
    x = (0.3, -0.5, 1.0, -2.0)
    e0 = model.energy(*x)
    for _ in range(5000):  # 5 s at 1 ms
        x = rk4_step(model, x, 0.0, 0.0, 1e-3)
    # RK4 at 1 ms: relative energy drift well below 1e-6 over 5 s.
    assert abs(model.energy(*x) - e0) / abs(e0) < 1e-6


def test_potential_gradient_is_gravity():
    p = ArmParameters(delta_e=0.4, friction=0.0, disturbance_amplitude=0.0)
    model, rho, h = PlantModel(p), p.rho(), 1e-6
    for q1, q2 in RNG.uniform(-3, 3, (20, 2)):
        dv1 = (model.energy(q1 + h, q2, 0, 0) - model.energy(q1 - h, q2, 0, 0)) / (2 * h)
        dv2 = (model.energy(q1, q2 + h, 0, 0) - model.energy(q1, q2 - h, 0, 0)) / (2 * h)
        g = gravity(rho, p.e1, p.e2, math.cos(q1), math.cos(q1 + q2), math.sin(q1 + q2))
        assert np.allclose((dv1, dv2), g, atol=1e-5)


def test_friction_and_disturbance_enter_eq1():
    p = ArmParameters()
    model = PlantModel(p)
    q1, q2, dq1, dq2 = 0.2, 0.4, 0.5, -0.7
    a = model.acceleration(q1, q2, dq1, dq2, 3.0, -1.0)
    M = _M(p.rho(), q2)
    cd = coriolis_dq(p.rho(), math.cos(q2), math.sin(q2), dq1, dq2)
    g = gravity(p.rho(), p.e1, p.e2, math.cos(q1), math.cos(q1 + q2), math.sin(q1 + q2))
    f = 2.0 * np.sign([dq1, dq2]) + 10.0 * np.sin([dq1, dq2])
    expected = np.linalg.solve(M, np.array([3.0, -1.0]) - cd - g - f)
    assert np.allclose(a, expected, rtol=1e-12)


def test_plant_rejects_nonfinite_torque_and_keeps_state():
    plant = Plant()
    plant.reset((0.1, 0.2), (0.0, 0.0))
    before = plant.x
    with pytest.raises(ValueError):
        plant.step(float('nan'), 0.0)
    assert plant.x == before


def test_torque_limit_clamps():
    plant = Plant(torque_limit=50.0)
    assert plant.step(120.0, -80.0) == (50.0, -50.0)


def test_batch_plant_matches_single_plants():
    params = [ArmParameters(payload_scale=s, friction=f) for s, f in ((0.5, 1.0), (1.5, 3.0))]
    batch = BatchPlant(params)
    batch.reset([[0.1, -0.2], [0.3, 0.4]], [[0.0, 1.0], [-1.0, 0.5]])
    singles = [Plant(p) for p in params]
    singles[0].reset((0.1, -0.2), (0.0, 1.0))
    singles[1].reset((0.3, 0.4), (-1.0, 0.5))
    tau = np.array([[10.0, -3.0], [-5.0, 7.0]])
    for _ in range(100):
        batch.step(tau)
        for i, plant in enumerate(singles):
            plant.step(*tau[i])
    for i, plant in enumerate(singles):
        assert np.allclose(batch.state[i], plant.x, rtol=1e-12, atol=1e-12)
    assert ARRAY_OPS.sgn(np.array([0.0]))[0] == 0.0


def test_nominal_model_scales_rho():
    nominal = NominalModel.from_params(ArmParameters(), model_error=0.2)
    assert nominal.rho == pytest.approx(tuple(1.2 * r for r in ArmParameters().rho()))
    with pytest.raises(ValueError):
        NominalModel.from_params(ArmParameters(), model_error=-1.5)
