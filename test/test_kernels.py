"""The compiled kernels of the URDF tick (control/kernels.py) against the numpy/Python paths."""

import json
import os
import subprocess
import sys

from kernel_test_utils import DESIGNS, Nominal, random_weights
from nnftsmc_ros.arm.robot_plant import rk4_arrays
from nnftsmc_ros.arm.trajectory import JointReference, MultiSineReference, Sine
from nnftsmc_ros.control import kernels
from nnftsmc_ros.control.controllers import (DDPGNNFTSMC, NNFTSMC, nnftsmc_joint,
                                             TDENNFTSMC, validate_gains)
from nnftsmc_ros.learning.compensator import Compensator
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _states(rng, n, count):
    scale = 10.0 ** rng.uniform(-4, 0, size=(count, 5, 1))
    return rng.normal(size=(count, 5, n)) * scale


@pytest.mark.parametrize('gains', [{}, {'switching_boundary': 0.05, 'Lambda': 2.0},
                                   {'e2_boundary': 0.0, 'epsilon': 0.1}])
def test_joint_kernel_is_nnftsmc_joint_bit_for_bit(gains):
    g = validate_gains('ddpg_nnftsmc', gains)
    row = kernels.nnftsmc_gain_array([g])[0]
    rng = np.random.default_rng(3)
    for e1, e2, ddqd in rng.normal(size=(3000, 3)) * 10.0 ** rng.uniform(-5, 1, (3000, 1)):
        assert kernels.nnftsmc_sv(e1, e2, ddqd, *row[:7]) == nnftsmc_joint(g, e1, e2, ddqd)
    assert kernels.nnftsmc_sv(0.0, 0.0, 0.0, *row[:7]) == nnftsmc_joint(g, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('n', [2, 6, 7])
@pytest.mark.parametrize('law', ['nnftsmc', 'ddpg_nnftsmc', 'tde_nnftsmc'])
def test_compiled_law_gives_the_python_laws_floats(n, law):
    nominal = Nominal(n, n)
    cls = {'nnftsmc': NNFTSMC, 'ddpg_nnftsmc': DDPGNNFTSMC, 'tde_nnftsmc': TDENNFTSMC}[law]
    compiled = cls(nominal, 0.001)
    python = cls(nominal, 0.001)
    python._kernels = None  # the interpreted per-joint path (surfaces, coupling)
    assert compiled._kernels is kernels
    for q, dq, qd, dqd, ddqd in _states(np.random.default_rng(n), n, 300):
        args = (0.0, tuple(q), tuple(dq), tuple(qd), tuple(dqd), tuple(ddqd))
        assert compiled.compute(*args) == python.compute(*args)
        assert compiled.s == python.s


@pytest.mark.parametrize('n', [2, 6, 7])
@pytest.mark.parametrize('design', sorted(DESIGNS))
def test_compiled_compensator_agrees_with_numpy_actors(n, design):
    weights = random_weights(n, DESIGNS[design], seed=n)
    nominal = Nominal(n, 10 + n)
    compiled = Compensator(weights, nominal, 0.001)
    numpy_path = Compensator(weights, nominal, 0.001)
    numpy_path._kernels = None
    rng = np.random.default_rng(20 + n)
    for k, state in enumerate(_states(rng, n, 200)):
        x = np.concatenate([state.ravel(), rng.normal(size=5 * n) * 0.01])
        x[8 * n:] *= 1e3  # tau_prev, tau_base: N m
        a, b = compiled(x), numpy_path(x)
        # Sums in another order than OpenBLAS's: a few units in the last place.
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * weights.a_max.max())
        np.testing.assert_allclose(compiled.last_raw, numpy_path.last_raw, rtol=1e-12,
                                   atol=1e-9)
        assert compiled.last_raw.shape == (5 * n,) and compiled.last_u.shape == (n,)
        assert len(compiled.d_hat) == n and (k == 0) == (max(map(abs, compiled.d_hat)) == 0)


def test_compiled_compensator_keeps_the_expert_prior():
    design = DESIGNS['plain']
    n = 7
    nominal = Nominal(n, 5)
    with_prior = random_weights(n, design, seed=1, prior=True)
    compiled, numpy_path = (Compensator(with_prior, nominal, 0.001) for _ in range(2))
    numpy_path._kernels = None
    plain = Compensator(random_weights(n, design, seed=1), nominal, 0.001)
    rng = np.random.default_rng(8)
    for state in _states(rng, n, 50):
        x = np.concatenate([state.ravel(), rng.normal(size=5 * n)])
        a, b, c = compiled(x), numpy_path(x), plain(x)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-10)
        assert not np.allclose(a, c)  # the prior changes the action


@pytest.mark.parametrize('n', [2, 6, 7])
def test_rk4_kernels_are_rk4_arrays_bit_for_bit(n):
    rng = np.random.default_rng(n)
    stiffness = rng.normal(size=(n, n))
    coefficients = np.array([rng.uniform(0, 1, n), rng.uniform(0, 2, n), rng.uniform(0, 3, n)])
    coefficients[:, 0] = 0.0  # a joint without losses

    def acceleration(q, w, drive):
        return drive - stiffness.dot(np.sin(q)) - 0.3 * w

    def drive_of(tau, w):
        b, f, d = coefficients
        return tau - b * w - f * np.sign(w) - d * np.sin(w)

    stage, work = np.empty((3, n)), np.empty((6, n))
    for _ in range(50):
        q, w, tau = rng.normal(size=(3, n))
        w[-1] = 0.0  # sgn(0) = 0
        want = rk4_arrays(lambda q_, w_, t_: acceleration(q_, w_, drive_of(t_, w_)), q, w,
                          tau, 0.001)
        q1, w1 = q.copy(), w.copy()
        kernels.rk4_begin(stage, q1, w1, tau, coefficients)
        for k in (1, 2, 3):
            kernels.rk4_stage(k, acceleration(*stage), stage, work, q1, w1, tau, coefficients,
                              0.001)
        kernels.rk4_finish(acceleration(*stage), work, q1, w1, 0.001)
        assert q1.tolist() == want[0].tolist() and w1.tolist() == want[1].tolist()


def test_clamp_kernel_counts_and_refuses_non_finite():
    counts = np.zeros(3, dtype=np.int64)
    tau = np.array([5.0, -7.0, 0.5])
    assert kernels.clamp_torque(tau, -np.ones(3), np.ones(3) * 2.0, counts) == 2
    assert tau.tolist() == [2.0, -1.0, 0.5] and counts.tolist() == [1, 1, 0]
    bad = np.array([1.0, np.nan, 9.0])
    assert kernels.clamp_torque(bad, -np.ones(3), np.ones(3), counts) == -1
    assert bad[2] == 9.0 and counts.tolist() == [1, 1, 0]


@pytest.mark.parametrize('n', [1, 3, 7])
def test_multisine_kernel_is_the_joint_references_floats(n):
    rng = np.random.default_rng(n)
    joints = [JointReference(float(rng.normal()), tuple(
        Sine(*rng.uniform(0.1, 3.0, 3)) for _ in range(j % 3 + 1))) for j in range(n)]
    reference = MultiSineReference(joints)
    for t in np.linspace(0.0, 20.0, 101):
        want = tuple(zip(*[j.sample(t) for j in joints]))
        assert reference.sample(float(t)) == want


def _run(code, env=None):
    env = dict(os.environ, PYTHONPATH=ROOT, **(env or {}))
    return subprocess.Popen([sys.executable, '-c', code], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


_SMALL = """
import json, numpy as np
from nnftsmc_ros.control import kernels
out = np.empty((3, 2))
kernels.multisine_into(out, 0.25, np.zeros(2), np.array([0, 1, 2]), np.ones(2),
                       np.array([1.0, 2.0]), np.zeros(2))
print(json.dumps([kernels.COMPILED, kernels.nnftsmc_sv(0.01, -0.2, 0.3, 10.0, 10.0, 2.27,
                  1.9, 0.0, 0.0, 0.05), out.tolist()]))
"""


_NO_CACHE_DIR = """
from numba.core import caching
def refuse(self):
    raise OSError('read-only')
caching._CacheLocator.ensure_cache_path = refuse  # no cache location anywhere
"""


@pytest.mark.processes
def test_cold_cache_two_processes_at_once_and_without_numba(tmp_path):
    """Two processes compile into one empty cache at once; one has no cache, one no numba."""
    cache = str(tmp_path / 'numba_cache')
    procs = [_run(_SMALL, {'NUMBA_CACHE_DIR': cache}) for _ in range(2)]
    if kernels.COMPILED:  # read-only install: compiled in memory
        procs.append(_run(_NO_CACHE_DIR + _SMALL, {'NUMBA_CACHE_DIR': str(tmp_path / 'none')}))
    procs.append(_run(_SMALL, {'NNFTSMC_NO_NUMBA': '1'}))
    results = []
    for proc in procs:
        out, err = proc.communicate(timeout=240)
        assert proc.returncode == 0, err
        results.append(json.loads(out))
    assert [r[0] for r in results] == [kernels.COMPILED] * (len(procs) - 1) + [False]
    assert all(r[1:] == results[0][1:] for r in results)  # the same floats, compiled or not
    if kernels.COMPILED:
        assert os.listdir(cache)  # the cache was written
        assert not os.path.exists(tmp_path / 'none')  # nothing written without a location


@pytest.mark.processes
def test_warm_up_compiles_what_a_panda_run_uses():
    code = """
import json
from nnftsmc_ros.control import kernels
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.control.step import load_checkpoint_compensator
kernels.warm_up()
names = [n for n in dir(kernels) if hasattr(getattr(kernels, n), 'signatures')]
before = {n: len(getattr(kernels, n).signatures) for n in names}
sc = load_scenario('config/scenarios/panda_default.yaml')
comp = load_checkpoint_compensator(sc, 'checkpoints/ddpg_compensator_panda.npz')
for name in ('ddpg_nnftsmc', 'nnftsmc'):
    run_episode(sc, build_law(sc, name, compensator=comp if name == 'ddpg_nnftsmc' else None),
                steps=3)
print(json.dumps([before, {n: len(getattr(kernels, n).signatures) for n in names}]))
"""
    proc = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                          text=True, timeout=240, env=dict(os.environ, PYTHONPATH=ROOT))
    assert proc.returncode == 0, proc.stderr
    before, after = json.loads(proc.stdout)
    if kernels.COMPILED:
        assert (before['ddpg_nnftsmc_tick'] == before['compensator_tick']
                == before['plant_stage'] == 1)
    assert after == before  # nothing compiled beyond warm_up's types
