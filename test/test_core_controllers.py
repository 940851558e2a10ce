"""Control-law tests: eq. 11-13 behaviour, boundedness, gain validation, the compensator slot."""

from dataclasses import replace
import math

from nnftsmc_ros.arm.dynamics import NominalModel
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import (
    DEFAULT_GAINS, LAW_NAMES, make_law, nnftsmc_batch, nnftsmc_kernel, sig, sig_bl,
    SIGNAL_NAMES, validate_gains)
from nnftsmc_ros.control.simulate import build_law, run_episode
import numpy as np
import pytest

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def scenario():
    return load_scenario()


def exact(scenario, **changes):
    """Return the scenario with no uncertainty at all: D = 0 (no gravity, friction, tau_d)."""
    params = scenario.params.with_(e2=0.0, friction=0.0, disturbance_amplitude=0.0)
    return replace(scenario, params=params, **changes)


def test_sig_function():
    assert sig(-4.0, 0.5) == -2.0 and sig(9.0, 0.5) == 3.0 and sig(0.0, 0.3) == 0.0
    assert sig_bl(0.5, 0.5, 0.0) == sig(0.5, 0.5)
    # Inside the boundary layer sig_bl is linear, continuous at the edge.
    assert sig_bl(0.01, 0.1, 0.02) == pytest.approx(0.01 * 0.02 ** -0.9)
    assert sig_bl(0.02, 0.1, 0.02) == pytest.approx(sig(0.02, 0.1))


@pytest.mark.parametrize('name', LAW_NAMES)
def test_every_law_bounded_and_finite_on_default_scenario(scenario, name):
    ep = run_episode(scenario, build_law(scenario, name))
    assert ep.diverged_at is None
    assert len(ep.t) == scenario.steps
    table = ep.table()
    assert np.all(np.isfinite(table))
    assert np.max(np.abs(ep.q - ep.qd)) < 0.5  # rad: every law tracks sin(t) roughly
    assert np.max(np.abs(ep.tau)) < 1000.0     # N m


def test_nnftsmc_exact_model_stalls_against_eq18(scenario):
    """
    Document the measured reaching behaviour against eq. 18/22 (t_r = |s(0)| / eps).

    With D = 0 and the arm at rest at q = 0 (s(0) = -0.1), eq. 18 bounds the reaching time
    by 0.1 / 0.1 = 1 s.  Measured: e2 collapses to ~0 within 0.5 s, and since ds/dt carries
    |e2|^(eta-1) (eq. 13) the reaching stalls: |s| is still above 0.05 on joint 1 at 10 s.
    """
    sc = exact(scenario)
    ep = run_episode(sc, build_law(sc, 'nnftsmc'))
    s = np.abs(ep.s)
    assert ep.s[0] == pytest.approx((-0.1, -0.1))
    assert np.all(s[:, 0] > 0.05)                 # never reaches, against eq. 18's 1 s
    assert s[-1, 0] < s[1000, 0] < s[0, 0]        # but |s| still decreases, slowly
    e2 = np.abs(ep.dq - ep.dqd)
    assert np.max(e2[500:]) < 0.01                # the |e2|^(eta-1) factor is ~0
    rms1 = math.sqrt(np.mean((ep.q[:, 0] - ep.qd[:, 0]) ** 2))
    assert 0.05 < rms1 < 0.09                     # measured 0.0689 rad


def test_nnftsmc_exact_model_on_surface_holds_it(scenario):
    """Started on s = 0 (q = q_d, dq = dq_d) with D = 0, NNFTSMC holds s ~ 0 (eq. 13)."""
    sc = exact(scenario, velocity=(1.0, 1.0))
    ep = run_episode(sc, build_law(sc, 'nnftsmc'))
    assert np.max(np.abs(ep.s)) < 1e-3
    assert np.max(np.abs(ep.q - ep.qd)) < 1e-3


def test_nnftsmc_cancels_nominal_dynamics():
    """On the nominal model, s = 0 and e = 0 the law is C~ dq + M~ ddq_d (eq. 12)."""
    nominal = NominalModel((6.0, 3.0, 2.5, 0.1))
    g = validate_gains('nnftsmc')
    q2, dq1, dq2 = 0.4, 0.3, -0.2
    tau1, tau2, s1, s2 = nnftsmc_kernel(g, nominal, q2, dq1, dq2, 0.0, 0.0, 0.0, 0.0, 1.5, -0.5)
    m11, m12, m22, cd1, cd2 = nominal.terms(q2, dq1, dq2)
    assert (s1, s2) == (0.0, 0.0)
    assert tau1 == pytest.approx(cd1 + m11 * 1.5 - m12 * 0.5)
    assert tau2 == pytest.approx(cd2 + m12 * 1.5 - m22 * 0.5)


def test_nnftsmc_sliding_variable_eq11():
    nominal = NominalModel((6.0, 3.0, 2.5, 0.0))
    g = validate_gains('nnftsmc')
    e1, e2 = 0.2, -0.3
    _, _, s1, _ = nnftsmc_kernel(g, nominal, 0.0, 0.0, 0.0, e1, 0.0, e2, 0.0, 0.0, 0.0)
    expected = e1 + abs(e1) ** (25 / 11) / 10 - abs(e2) ** (21 / 11) / 10
    assert s1 == pytest.approx(expected)


def test_batch_kernel_equals_scalar_kernel():
    nominal = NominalModel((6.0, 3.0, 2.5, 0.1))
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (9, 16))
    g = dict(DEFAULT_GAINS['nnftsmc'])
    batch = nnftsmc_batch(g, nominal, *x)
    for i in range(16):
        scalar = nnftsmc_kernel(g, nominal, *x[:, i])
        assert np.allclose([b[i] for b in batch], scalar, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('law,gains', [
    ('nnftsmc', {'eta': 2.5}), ('nnftsmc', {'eta': 1.0}), ('nnftsmc', {'alpha': 0.0}),
    ('nnftsmc', {'kd': float('nan')}), ('nnftsmc', {'kd': '160'}), ('nnftsmc', {'nope': 1.0}),
    ('tsmc', {'q_over_p': 1.2}), ('ntsmc', {'p_over_q': 0.5}), ('rbf_smc', {'width': -1.0}),
    ('sliding', {})])
def test_bad_gains_refused_with_reason(law, gains):
    with pytest.raises(ValueError) as info:
        validate_gains(law, gains)
    assert str(info.value)


def test_compensator_slot_adds_torque_and_sees_signals(scenario):
    seen = []

    class Constant:
        def reset(self):
            seen.clear()

        def __call__(self, signals):
            seen.append(signals.copy())
            return np.array([1.5, -2.0])

    nominal = NominalModel.from_params(scenario.params)
    plain = make_law('ddpg_nnftsmc', nominal, 0.001)
    comp = make_law('ddpg_nnftsmc', nominal, 0.001, compensator=Constant())
    args = (0.0, (0.1, -0.1), (0.2, 0.3), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0))
    t0 = plain.compute(*args)
    t1 = comp.compute(*args)
    assert t1 == pytest.approx((t0[0] + 1.5, t0[1] - 2.0))
    x = dict(zip(SIGNAL_NAMES, seen[-1]))
    assert x['e1_1'] == pytest.approx(0.1) and x['e2_2'] == pytest.approx(-0.7)
    assert x['tau_base1'] == pytest.approx(t0[0]) and x['tau_prev1'] == 0.0
    comp.compute(*args)
    assert dict(zip(SIGNAL_NAMES, seen[-1]))['tau_prev1'] == pytest.approx(t1[0])


def test_nonfinite_compensation_never_reaches_the_arm(scenario):
    nominal = NominalModel.from_params(scenario.params)
    law = make_law('ddpg_nnftsmc', nominal, 0.001,
                   compensator=lambda x: np.array([float('nan'), 1.0]))
    ref = make_law('ddpg_nnftsmc', nominal, 0.001)
    args = (0.0, (0.1, -0.1), (0.2, 0.3), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0))
    assert law.compute(*args) == ref.compute(*args)


def test_rbf_weights_adapt(scenario):
    law = build_law(scenario, 'rbf_smc')
    run_episode(scenario, law, steps=2000)
    assert law.diagnostics()['weight_norm'] > 1.0
    law.reset()
    assert law.diagnostics()['weight_norm'] == 0.0
