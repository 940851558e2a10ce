"""The fast tick paths of URDF arms give the floats of the plain numpy formulas (doc/speed.md)."""

from nnftsmc_ros.arm.robot_plant import (_drive, rk4_arrays, RobotPlant,
                                         RobotPlantParameters)
from nnftsmc_ros.arm.urdf_model import TERMS_KEPT, UrdfModel
from nnftsmc_ros.control.controllers import coupling
from nnftsmc_ros.control.loop_delay import _median
from nnftsmc_ros.learning.compensator import (ActorWeights, NumpyActors,
                                              STACKED_HIDDEN_JOINTS, tde_estimate_joints)
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _numpy_step(plant, q, dq, tau):
    """One RK4 step of the plant with the array formulas (rk4_arrays, _drive, one ABA)."""
    model = plant.true_model

    def acceleration(q, dq, tau):
        return model.pin.aba(model.model, model.data, model.pin_q(q), dq,
                             _drive(plant._terms, tau, dq))
    return rk4_arrays(acceleration, q, dq, tau, plant.dt)


@pytest.mark.parametrize('robot, params', [
    ('panda', RobotPlantParameters(payload_mass=1.0, viscous=0.4, friction=0.8,
                                   disturbance_amplitude=1.5)),
    ('ur5', RobotPlantParameters(friction=[0.0, 1.0, 0.0, 2.0, 0.0, 0.5])),
    ('ur5', RobotPlantParameters(viscous=0.0, friction=0.0)),  # no loss term at all
    ('kinova', RobotPlantParameters(viscous=0.1, disturbance_amplitude=0.3)),  # continuous
])
def test_list_rk4_gives_the_floats_of_the_array_rk4(robot, params):
    model = UrdfModel.load(robot)
    plant = RobotPlant(model, params, dt=0.001)
    rng = np.random.default_rng(len(robot))
    q = np.clip(model.neutral() + rng.normal(0.0, 0.3, model.n), model.position_lower,
                model.position_upper)
    dq = rng.normal(0.0, 1.0, model.n)
    dq[0] = 0.0  # sgn(0) = 0 on one joint
    plant.reset(q, dq)
    limit = plant.torque_limit
    for _ in range(60):
        tau = rng.normal(0.0, 0.6, model.n) * limit  # some beyond the limit
        applied = plant.step_joints(tuple(tau.tolist()))
        clipped = np.minimum(np.maximum(tau, -limit), limit)
        assert applied.tolist() == clipped.tolist()
        q, dq = _numpy_step(plant, q, dq, clipped)
        assert plant.position == tuple(q.tolist()) and plant.velocity == tuple(dq.tolist())
    assert plant.clamped > 0 and plant.clamped_joints.sum() >= plant.clamped


def test_mass_and_bias_are_the_model_terms_remembered_for_two_states():
    model = UrdfModel.load('panda')
    rng = np.random.default_rng(1)
    states = [(tuple(rng.normal(0.0, 0.5, 7).tolist()), tuple(rng.normal(0.0, 1.0, 7).tolist()))
              for _ in range(4)]
    first = model.mass_and_bias(*states[0])
    assert np.array_equal(first[0], model.mass_matrix(states[0][0]))
    assert np.array_equal(first[1], model.bias(*states[0]))
    assert not first[0].flags.writeable and not first[1].flags.writeable
    assert model.mass_and_bias(*states[0]) is first  # remembered: no pinocchio call
    for q, dq in states[1:]:
        mass, bias = model.mass_and_bias(np.array(q), list(dq))  # any sequence type
        assert np.array_equal(mass, model.mass_matrix(q))
        assert np.array_equal(bias, model.bias(q, dq))
    assert len(model._terms) == TERMS_KEPT
    assert model.mass_and_bias(*states[0]) is not first  # forgotten, computed again
    moved = states[0][0][:6] + (states[0][0][6] + 1e-12,)
    assert not np.array_equal(model.mass_and_bias(moved, states[0][1])[1], first[1])


def test_coupling_and_time_delay_estimate_are_the_numpy_formulas():
    model = UrdfModel.load('ur5')
    rng = np.random.default_rng(2)
    f = coupling(model)
    for _ in range(50):
        q, dq, v, dq2, tau = (rng.normal(0.0, 1.0, 6) for _ in range(5))
        expected = model.bias(q, dq) + model.mass_matrix(q) @ v
        assert f(tuple(q.tolist()), tuple(dq.tolist()), v.tolist()) == tuple(expected.tolist())
        d = tde_estimate_joints(model, q.tolist(), dq.tolist(), dq2.tolist(), tau.tolist(),
                                0.001)
        expected = tau - model.mass_matrix(q) @ ((dq2 - dq) / 0.001) - model.bias(q, dq)
        assert d == tuple(expected.tolist())


def _random_weights(n, seed):
    rng = np.random.default_rng(seed)
    layers = [[(rng.normal(0.0, 0.3, (32, 5)), rng.normal(0.0, 0.1, 32)),
               (rng.normal(0.0, 0.2, (64, 32)), rng.normal(0.0, 0.1, 64)),
               (rng.normal(0.0, 0.2, (1, 64)), rng.normal(0.0, 0.1, 1))] for _ in range(n)]
    return ActorWeights(layers, np.tile([0.01, 0.5, 0.01, 50.0, 1.0], (n, 1)), np.full(n, 20.0))


def _block_diagonal_forward(weights, raw):
    """Return the actors' outputs from one block-diagonal network (scales folded in)."""
    n = weights.n_joints
    x = np.asarray(raw)
    for k in range(3):
        blocks = [joint[k][0] for joint in weights.layers]
        rows, cols = blocks[0].shape
        big = np.zeros((n * rows, n * cols))
        for j, w in enumerate(blocks):
            big[j * rows:(j + 1) * rows, j * cols:(j + 1) * cols] = w
        if k == 0:
            big = big * (1.0 / weights.feature_scale).ravel()
        x = big @ x + np.concatenate([joint[k][1] for joint in weights.layers])
        x = np.maximum(x, 0.0) if k < 2 else np.tanh(x)
    return x


@pytest.mark.parametrize('n', [2, 3, 7])
def test_stacked_hidden_layer_gives_the_block_diagonal_floats(n):
    weights = _random_weights(n, n)
    actors = NumpyActors(weights)
    assert (actors._stacked is not None) == (n >= STACKED_HIDDEN_JOINTS)
    rng = np.random.default_rng(n)
    for _ in range(300):
        raw = rng.normal(0.0, 0.05, 5 * n) * np.tile([1.0, 10.0, 1.0, 1000.0, 20.0], n)
        assert actors.forward(raw).tolist() == _block_diagonal_forward(weights, raw).tolist()
    batch = rng.normal(0.0, 0.05, (4, 5 * n))
    assert np.allclose(actors.forward(batch)[1], actors.forward(batch[1]), atol=1e-14)


def test_loop_delay_median_is_numpys():
    rng = np.random.default_rng(3)
    for size in (1, 2, 19, 20):
        for _ in range(200):
            values = rng.integers(0, 65, size).tolist()
            assert _median(values) == float(np.median(values))
