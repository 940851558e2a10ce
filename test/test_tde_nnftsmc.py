"""The non-learned expert as a law: tde_nnftsmc (NNFTSMC + time-delay estimate + reaching)."""

import dataclasses
import math

from nnftsmc_ros.arm.dynamics import ArmParameters, ARRAY_OPS, NominalModel, Plant
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import (DEFAULT_GAINS, LAW_NAMES, LAWS, make_law,
                                             nnftsmc_kernel, validate_gains)
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, CompensatorDesign,
                                              needed_compensation)
from nnftsmc_ros.learning.live import RewardWeights
from nnftsmc_ros.learning.training import LAW_GAINS, Randomisation, VecArms
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_registered_after_the_paper_laws():
    """Appended to LAW_NAMES (the others keep their order) and known to make_law."""
    assert LAW_NAMES[:5] == ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc', 'ddpg_nnftsmc')
    assert LAW_NAMES[5] == 'tde_nnftsmc' and 'tde_nnftsmc' in LAWS
    assert set(DEFAULT_GAINS) == set(LAW_NAMES)
    law = make_law('tde_nnftsmc', NominalModel.from_params(ArmParameters()), 0.001)
    assert law.name == 'tde_nnftsmc'
    with pytest.raises(ValueError):
        validate_gains('tde_nnftsmc', {'a_max': [400.0, 0.0]})
    with pytest.raises(ValueError):
        validate_gains('tde_nnftsmc', {'e_corner': -1.0})


def test_tde_nnftsmc_cancels_known_d():
    """Exact model, D constant over the tick: D_tde = D and, on the reference, a = bounded D."""
    nominal = NominalModel.from_params(ArmParameters())
    dt = 0.001
    law = make_law('tde_nnftsmc', nominal, dt)
    d = np.array([37.0, -12.5])  # N m, the lumped uncertainty of eq. 2-3
    q, dq = (0.3, -0.4), (0.5, 0.2)
    tau_prev = law.compute(0.0, q, dq, q, dq, (0.0, 0.0))  # first tick: D_tde = 0
    assert law.d_hat == (0.0, 0.0)
    # The exact nominal plant with D over one Euler tick: M~ ddq = tau - C~ dq - D.
    m11, m12, m22, cd1, cd2 = nominal.terms(q[1], dq[0], dq[1])
    rhs = np.array(tau_prev) - np.array([cd1, cd2]) - d
    ddq = np.linalg.solve(np.array([[m11, m12], [m12, m22]]), rhs)
    dq_next = (dq[0] + dt * ddq[0], dq[1] + dt * ddq[1])
    q_next = (q[0] + dt * dq[0], q[1] + dt * dq[1])
    tau = law.compute(dt, q_next, dq_next, q_next, dq_next, (0.0, 0.0))
    assert law.d_hat == pytest.approx(tuple(d), abs=1e-6)
    a_max = (400.0, 200.0)
    a = tuple(am * math.tanh(dj / am) for am, dj in zip(a_max, d))
    assert law.compensation == pytest.approx(a, abs=1e-6)
    base = nnftsmc_kernel(validate_gains('tde_nnftsmc'), nominal, q_next[1], dq_next[0],
                          dq_next[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert tau == pytest.approx((base[0] + a[0], base[1] + a[1]), abs=1e-6)


@pytest.mark.parametrize('limit', [None, (400.0, 200.0)])
def test_equals_the_training_expert(limit):
    """
    Tick by tick, the law's compensation is the expert of learning.training (one arm).

    Also with the plant's torque limit (the t = 0 spike of the default scenario is clamped):
    the law's estimate from its clamped output equals the training arms' from the applied
    torque.
    """
    sc = dataclasses.replace(load_scenario(), torque_limit=limit)
    env = VecArms(1, sc.dt, CompensatorDesign(), LAW_GAINS, Randomisation(p_default=1.0),
                  RewardWeights(), seed=3, torque_limit=limit)
    env.reset()
    # Make the batch arm the default scenario's arm exactly.
    env.plant.reset(np.zeros((1, 2)), np.zeros((1, 2)))
    env.nominal = NominalModel.from_params(sc.params)
    env.prev = None
    env.observe()
    law = build_law(sc, 'tde_nnftsmc')
    law.reset()
    for _ in range(300):
        x = env.plant.x
        qd, dqd, ddqd = env.reference(env.k * env.dt)
        tau = law.compute(env.k * env.dt, (x[0][0], x[1][0]), (x[2][0], x[3][0]),
                          qd[0], dqd[0], ddqd[0])
        u = env.expert()
        assert tau == pytest.approx(tuple(env.tau_base[0] + env.a_max * u[0]), abs=1e-7)
        env.step(u)


def test_reaching_term_matches_the_compensator_design():
    """The law's a* uses the same reaching reference as compensator.needed_compensation."""
    design = CompensatorDesign()
    e1 = np.array([-1.0, -0.02, 0.0, 0.005, 0.8])
    e2 = np.array([0.3, -0.1, 0.0, 0.2, -1.0])
    want = needed_compensation(5.0, e1, e2, 400.0, design, ARRAY_OPS)
    g = validate_gains('tde_nnftsmc')
    ls, ll, ec = g['lambda_small'], g['lambda_large'], g['e_corner']
    got = 5.0 - g['kv'][0] * (e2 + ll * e1 + (ls - ll) * ec * np.tanh(e1 / ec))
    assert np.allclose(got, want)


def test_default_scenario_tracks_tightly():
    """On the default scenario the expert tracks far better than NNFTSMC (doc/ddpg.md)."""
    sc = load_scenario()
    m = run_episode(sc, build_law(sc, 'tde_nnftsmc')).metrics()
    ref = run_episode(sc, build_law(sc, 'nnftsmc')).metrics()
    assert max(m['rms_position']) < 0.006
    assert max(m['rms_position']) < 0.2 * min(ref['rms_position'])
    assert max(m['torque_tv_per_s']) < 200.0


def test_non_finite_state_gives_no_nan_torque_from_the_estimate():
    """A NaN velocity makes D_tde non-finite: the compensation is dropped, not sent."""
    law = make_law('tde_nnftsmc', NominalModel.from_params(ArmParameters()), 0.001)
    law.compute(0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    law.compute(0.001, (0.0, 0.0), (float('nan'), 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert law.compensation == (0.0, 0.0)


def _saturated_run(name, known_limit, measured, limit=(45.0, 45.0), n=1000):
    """
    Run a law from 1 rad off on an arm with a low torque limit; return the estimate errors.

    Returns |D_tde - D| (N m, worse joint) on every tick that follows a clamped one, D the
    true lumped uncertainty G + F + tau_d at the start of that clamped tick (rho^ = rho).
    ``known_limit``: the law is told the plant's limit; ``measured``: it is handed the
    applied torque after each tick (as run_episode and the controller node do).
    """
    params, dt = ArmParameters(), 0.001
    nominal = NominalModel.from_params(params)
    comp = None
    if name == 'ddpg_nnftsmc':
        comp = Compensator(ActorWeights.random(seed=1))
    law = make_law(name, nominal, dt, compensator=comp,
                   torque_limit=limit if known_limit else None)
    plant = Plant(params, dt, limit)
    plant.reset((1.0, 0.0), (0.0, 0.0))
    errors, d_true, clamped = [], None, False
    for k in range(n):
        t = k * dt
        x = plant.x
        tau = law.compute(t, (x[0], x[1]), (x[2], x[3]), (math.sin(t),) * 2,
                          (math.cos(t),) * 2, (-math.sin(t),) * 2)
        d_hat = comp.d_hat if comp is not None else law.d_hat
        if clamped:  # this tick's estimate covers the clamped tick before it
            errors.append(max(abs(d_hat[0] - d_true[0]), abs(d_hat[1] - d_true[1])))
        applied = plant.step(*tau)
        clamped = applied != (float(tau[0]), float(tau[1]))
        if measured:
            law.set_applied(*applied)
        acc = plant.model.acceleration(x[0], x[1], x[2], x[3], 0.0, 0.0)
        m11, m12, m22, cd1, cd2 = nominal.terms(x[1], x[2], x[3])
        d_true = (-(m11 * acc[0] + m12 * acc[1]) - cd1, -(m12 * acc[0] + m22 * acc[1]) - cd2)
    return np.array(errors)


@pytest.mark.parametrize('law', ['tde_nnftsmc', 'ddpg_nnftsmc'])
def test_estimate_at_the_torque_limit_does_not_wind_up(law):
    """
    At the torque limit D_tde uses the applied (clamped) torque and stays on the true D.

    45 N m on both joints from 1 rad off: the commands are clamped for hundreds of ticks.
    Whether the law clamps its own output to the limit it knows or is handed the applied
    torque, the estimate stays within a few N m of D (the median within 0.5 N m); with
    neither (the estimate from the command, the behaviour before) it is off by the clipped
    excess, which grows tick by tick: the same check fails there.
    """
    known = _saturated_run(law, known_limit=True, measured=False)
    handed = _saturated_run(law, known_limit=False, measured=True)
    wound = _saturated_run(law, known_limit=False, measured=False)
    assert len(known) > 300 and len(wound) > 300
    np.testing.assert_array_equal(known, handed)  # the two ways give the same estimate
    assert np.median(known) < 0.5 and known.max() < 10.0
    assert np.median(wound) > 10.0 and wound.max() > 100.0


def test_set_applied_ignores_non_finite_and_keeps_the_clamped_output():
    """tau_prev: the output clamped to the known limit; a finite applied torque replaces it."""
    nominal = NominalModel.from_params(ArmParameters())
    law = make_law('tde_nnftsmc', nominal, 0.001, torque_limit=(5.0, 3.0))
    tau = law.compute(0.0, (1.0, -1.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert abs(tau[0]) > 5.0 and abs(tau[1]) > 3.0  # far off: the output exceeds the limit
    assert law.tau_prev == (math.copysign(5.0, tau[0]), math.copysign(3.0, tau[1]))
    assert not law.set_applied(math.nan, 1.0) and law.tau_prev[0] == math.copysign(5.0, tau[0])
    assert law.set_applied(1.5, -2.5) and law.tau_prev == (1.5, -2.5)
    unlimited = make_law('tde_nnftsmc', nominal, 0.001)
    assert unlimited.compute(0.0, (1.0, -1.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                             (0.0, 0.0)) == unlimited.tau_prev


def test_build_law_knows_the_scenario_limit():
    """build_law hands the scenario's plant.torque_limit to the law (default [400, 200])."""
    sc = load_scenario()
    assert build_law(sc, 'tde_nnftsmc').torque_limit == (400.0, 200.0)
    assert build_law(sc, 'ddpg_nnftsmc').torque_limit == sc.torque_limit
