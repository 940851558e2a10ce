"""Tests of the tick-side compensator (nnftsmc_ros.learning.compensator)."""

import math

from nnftsmc_ros.arm.dynamics import (ArmParameters, gravity, NominalModel, Plant)
from nnftsmc_ros.control.controllers import SIGNAL_NAMES
from nnftsmc_ros.learning.agent import DDPGAgent
from nnftsmc_ros.learning.compensator import (ActorWeights, benchmark_inference, Compensator,
                                              CompensatorDesign, FEATURE_NAMES, load_checkpoint,
                                              NumpyActors, OBS_DIM, save_checkpoint,
                                              tde_estimate, WeightError)
import numpy as np
import pytest
import torch

pytestmark = pytest.mark.unit


def _agents(seed=0):
    return [DDPGAgent(OBS_DIM, seed=seed + j) for j in range(2)]


def _weights(version=3):
    d = CompensatorDesign()
    return ActorWeights.from_agents(_agents(), [d.feature_scale] * 2, d.a_max, version)


def test_numpy_actors_match_torch():
    """The block-diagonal numpy copy computes what the two torch actors compute."""
    agents = _agents()
    d = CompensatorDesign()
    w = ActorWeights.from_agents(agents, [d.feature_scale] * 2, d.a_max)
    actors = NumpyActors(w)
    rng = np.random.default_rng(0)
    raw = rng.normal(size=(50, 2, OBS_DIM)) * np.asarray(d.feature_scale)
    got = actors.forward(raw.reshape(50, -1))
    single = np.array([actors.forward(r.reshape(-1)) for r in raw])
    with torch.no_grad():
        want = np.concatenate([agents[j].actor(torch.as_tensor(
            (raw[:, j] / np.asarray(d.feature_scale)).astype(np.float32))).numpy()
            for j in range(2)], axis=1)
    assert np.allclose(got, want, atol=1e-5)
    assert np.allclose(single, got, atol=1e-12)


def test_flat_round_trip_and_layout():
    """to_flat / from_flat reproduce the weights; the layout is labelled and contiguous."""
    w = _weights(version=17)
    data, dims = w.to_flat()
    assert data.dtype == np.float64 and data.ndim == 1
    assert dims[0] == ('header:8', 8, 0)
    assert dims[3] == ('j0/l1/weight:32x%d' % OBS_DIM, 32 * OBS_DIM, 14)
    offset = 0
    for _, size, stride in dims:
        assert stride == offset
        offset += size
    assert offset == data.size
    back = ActorWeights.from_flat(data, dims)
    assert back.version == 17 and back.hidden == (32, 64) and back.obs_dim == len(FEATURE_NAMES)
    for ja, jb in zip(w.layers, back.layers):
        for (wa, ba), (wb, bb) in zip(ja, jb):
            assert np.array_equal(wa, wb) and np.array_equal(ba, bb)
    assert np.array_equal(back.a_max, w.a_max)
    assert np.array_equal(back.feature_scale, w.feature_scale)


def _corrupt(fn):
    data, dims = _weights().to_flat()
    data = data.copy()
    dims = list(dims)
    out = fn(data, dims)
    return out if out is not None else (data, dims)


@pytest.mark.parametrize('mutate, reason', [
    (lambda d, m: (d[:-1], m), 'header implies'),
    (lambda d, m: (np.concatenate([d, [0.0]]), m), 'header implies'),
    (lambda d, m: d.__setitem__(0, 1.0), 'magic'),
    (lambda d, m: d.__setitem__(1, 5.0), 'format version'),
    (lambda d, m: d.__setitem__(1, 2.0), 'header implies'),  # format 2 needs the clip blocks
    (lambda d, m: d.__setitem__(1, 3.0), 'header implies'),  # format 3: the tanh blocks
    (lambda d, m: d.__setitem__(2, -1.0), 'version'),
    (lambda d, m: d.__setitem__(2, 1.5), 'version'),
    (lambda d, m: d.__setitem__(4, 6.0), 'input size'),
    (lambda d, m: d.__setitem__(3, 3.0), 'joints'),
    (lambda d, m: d.__setitem__(40, math.nan), 'non-finite'),
    (lambda d, m: d.__setitem__(4000, math.inf), 'non-finite'),
    (lambda d, m: d.__setitem__(13, 0.0), 'a_max'),
    (lambda d, m: d.__setitem__(8, -1.0), 'feature_scale'),
    (lambda d, m: (d, m[:-1]), 'dims'),
    (lambda d, m: (d, [('x:1', s, o) if k == 3 else (lbl, s, o)
                       for k, (lbl, s, o) in enumerate(m)]), 'layout dim'),
    (lambda d, m: (d.reshape(2, -1), m), '1-D'),
    (lambda d, m: (d[:4], m), 'too short'),
    (lambda d, m: (['a', 'b'], m), 'float vector'),
])
def test_bad_weights_rejected_with_reason(mutate, reason):
    """Corrupt, wrong-shape and non-finite vectors raise WeightError naming the problem."""
    data, dims = _corrupt(mutate)
    with pytest.raises(WeightError, match=reason):
        ActorWeights.from_flat(data, dims)


def test_hidden_size_change_is_consistent_or_rejected():
    """A header that claims other hidden sizes must come with matching data and labels."""
    data, dims = _weights().to_flat()
    data = data.copy()
    data[5] = 16.0
    with pytest.raises(WeightError):
        ActorWeights.from_flat(data, dims)
    with pytest.raises(WeightError):
        ActorWeights.from_flat(data, None)


def test_try_set_flat_keeps_last_good_actor():
    """A rejected message leaves the running actor and version untouched."""
    nominal = NominalModel.from_params(ArmParameters())
    comp = Compensator(_weights(version=1), nominal, 0.001)
    x = np.random.default_rng(1).normal(size=len(SIGNAL_NAMES))
    comp.reset()
    before = comp(x)
    data, dims = _weights(version=2).to_flat()
    bad = data.copy()
    bad[100] = math.nan
    ok, reason = comp.try_set_flat(bad, dims)
    assert not ok and 'non-finite' in reason
    assert comp.version == 1
    ok, reason = comp.try_set_flat(data, dims, min_version=5)
    assert not ok and 'older' in reason
    comp.reset()
    assert np.array_equal(comp(x), before)
    ok, reason = comp.try_set_flat(data, dims)
    assert ok and comp.version == 2


def test_checkpoint_round_trip(tmp_path):
    """save_checkpoint / load_checkpoint keep weights and metadata; a broken file is refused."""
    w = _weights(version=9)
    path = tmp_path / 'c.npz'
    save_checkpoint(str(path), w, {'command': 'train --seed 0'})
    back, meta = load_checkpoint(str(path))
    assert back.version == 9 and meta['command'] == 'train --seed 0'
    assert np.array_equal(back.to_flat()[0], w.to_flat()[0])
    path.write_bytes(b'not a checkpoint')
    with pytest.raises(WeightError, match='cannot read'):
        load_checkpoint(str(path))


def test_tde_recovers_lumped_uncertainty():
    """With rho^ = rho, the time-delay estimate equals G + F + tau_d over the tick."""
    params = ArmParameters()
    plant = Plant(params, 0.001)
    plant.reset((0.3, -0.4), (0.5, -0.7))
    nominal = NominalModel.from_params(params)
    x0 = plant.x
    tau = (20.0, -5.0)
    plant.step(*tau)
    x1 = plant.x
    d1, d2 = tde_estimate(nominal, x0[1], x0[2], x0[3], x1[2], x1[3], tau[0], tau[1], 0.001)
    g1, g2 = gravity(plant.model.rho, params.e1, params.e2, math.cos(x0[0]),
                     math.cos(x0[0] + x0[1]), math.sin(x0[0] + x0[1]))
    true1 = g1 + 2.0 * np.sign(x0[2]) + 10.0 * math.sin(x0[2])
    true2 = g2 + 2.0 * np.sign(x0[3]) + 10.0 * math.sin(x0[3])
    # The estimate is D averaged over the tick (state moves): agree to ~0.1 N m.
    assert abs(d1 - true1) < 0.2 and abs(d2 - true2) < 0.2


def test_inference_benchmark_reports_its_calls():
    """
    Both joints' inference: the benchmark times n calls and reports finite, ordered numbers.

    No wall-clock bound here (the machine is shared): the speed is the number ``ddpg_eval``
    prints (``doc/results.md``: p50 7.6 us, p99 19.5 us).  The benchmark's calls leave the
    compensator as a fresh one after a reset: same outputs on the same signals.
    """
    nominal = NominalModel.from_params(ArmParameters())
    comp = Compensator(_weights(), nominal, 0.001)
    stats = benchmark_inference(comp, n=3000)
    assert stats['calls'] == 3000
    assert 0.0 < stats['p50_us'] <= stats['p99_us'] <= stats['max_us'] < math.inf, stats
    fresh = Compensator(_weights(), nominal, 0.001)
    comp.reset()
    rng = np.random.default_rng(1)
    for _ in range(3):
        signals = rng.normal(0.0, 0.05, len(SIGNAL_NAMES))
        out = comp(signals)
        assert out.shape == (2,) and np.all(np.isfinite(out))
        assert np.array_equal(out, fresh(signals))
