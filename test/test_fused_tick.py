"""DDPG-NNFTSMC's one-call compiled tick against the per-kernel path (control/kernels.py)."""

from kernel_test_utils import DESIGNS, Nominal, random_weights
from nnftsmc_ros.control import kernels
from nnftsmc_ros.control.controllers import DDPGNNFTSMC
from nnftsmc_ros.learning.compensator import Compensator
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _pair(n, design, prior, limit):
    """Return (the law with the fused tick, the same law on the per-kernel path)."""
    nominal = Nominal(n, 30 + n)
    laws = []
    for _ in range(2):
        law = DDPGNNFTSMC(nominal, 0.001, compensator=Compensator(
            random_weights(n, DESIGNS[design], n, prior), nominal, 0.001))
        law.torque_limit = limit
        laws.append(law)
    laws[1]._tick_arguments = None  # base_torque, compensator(x), compensated_torque
    return laws


@pytest.mark.parametrize('n', [2, 6, 7])
@pytest.mark.parametrize('design, prior', [('plain', False), ('plain', True), ('clip', False),
                                           ('tanh', False)])
def test_fused_tick_gives_the_per_kernel_floats(n, design, prior):
    limit = [30.0] * n if design != 'tanh' else None
    fused, per_kernel = _pair(n, design, prior, limit)
    assert fused._tick_arguments is not None
    rng = np.random.default_rng(n)
    clamped = 0
    for k in range(150):
        scale = 10.0 ** rng.uniform(-4, 0, size=(5, 1))
        q, dq, qd, dqd, ddqd = (tuple(r) for r in (rng.normal(size=(5, n)) * scale).tolist())
        if k % 3 == 0:  # the plant's applied torque handed in, as the loop and the node do
            applied = rng.normal(size=n) * 20.0
            assert fused.set_applied(applied) == per_kernel.set_applied(applied)
        if k == 70:  # a reset in the middle: the estimate starts again from zero
            fused.forget_estimate()
            per_kernel.forget_estimate()
        a = fused.compute(0.0, q, dq, qd, dqd, ddqd)
        b = per_kernel.compute(0.0, q, dq, qd, dqd, ddqd)
        assert type(a) is tuple and a == b
        assert fused.s == per_kernel.s and fused.tau_prev == per_kernel.tau_prev
        assert fused.compensation == per_kernel.compensation
        cf, cp = fused.compensator, per_kernel.compensator
        assert cf.d_hat == cp.d_hat and len(cf.d_hat) == n
        assert cf.last_raw.tolist() == cp.last_raw.tolist()
        assert cf.last_u.tolist() == cp.last_u.tolist()
        clamped += limit is not None and fused.tau_prev != a
    assert limit is None or clamped > 0  # the limit was exercised


def test_fused_tick_hands_over_to_the_numpy_path_and_back():
    """Exploration noise (the numpy path) in the middle; then the compiled tick again."""
    n = 7
    fused, reference = _pair(n, 'plain', True, [40.0] * n)
    reference.compensator._kernels = None  # the numpy compensator throughout
    rng = np.random.default_rng(3)
    for k in range(90):
        explore = 30 <= k < 60
        for law in (fused, reference):
            law.compensator.set_exploration(0.2 if explore else 0.0, seed=k)
        q, dq, qd, dqd, ddqd = (tuple(r) for r in (rng.normal(size=(5, n)) * 0.01).tolist())
        a = np.array(fused.compute(0.0, q, dq, qd, dqd, ddqd))
        b = np.array(reference.compute(0.0, q, dq, qd, dqd, ddqd))
        # The compiled sums are not OpenBLAS's: a few units in the last place.
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fused.compensator.d_hat, reference.compensator.d_hat,
                                   rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fused.compensator.last_raw, reference.compensator.last_raw,
                                   rtol=1e-9, atol=1e-9)


def test_a_broken_actor_never_reaches_the_arm_on_the_fused_tick():
    n = 6
    fused, per_kernel = _pair(n, 'plain', False, [30.0] * n)
    for law in (fused, per_kernel):  # NaN output biases: past the weights' validation
        net, dims = law.compensator._actors.kernel_arrays()
        sizes = kernels.actor_block_sizes(*dims[2:].tolist())
        start = n * sum(sizes[:kernels.ACTOR_BLOCKS.index('b3')])
        net[start:start + n] = np.nan
    state = tuple([0.01] * n)
    a = fused.compute(0.0, state, state, state, state, state)
    assert a == per_kernel.compute(0.0, state, state, state, state, state)
    assert all(np.isfinite(a)) and fused.compensation == (0.0,) * n
