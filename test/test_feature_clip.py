"""The feature clip of the actor inputs Gamma (``CompensatorDesign.feature_clip``)."""

import dataclasses
import math

from feature_test_utils import agents, CLIP, SCALE, tick_and_training_side
from nnftsmc_ros.learning.compensator import (ActorWeights, check_feature_clip,
                                              CompensatorDesign, features, FORMAT_VERSION,
                                              FORMAT_VERSION_CLIP, load_checkpoint,
                                              normalise_features, NumpyActors, OBS_DIM,
                                              save_checkpoint, WeightError)
from nnftsmc_ros.learning.live import add_rows_to_buffers, ROW
from nnftsmc_ros.learning.replay import ReplayBuffer
from nnftsmc_ros.learning.rl import quick_rl_config, train_rl
from nnftsmc_ros.learning.training import make_weights
from nnftsmc_ros.learning.weights_auth import WeightGate
from nnftsmc_ros.tools.train import main as train_main
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_normalise_features_divides_then_clips_per_feature():
    """Gamma = raw / scale, then each feature clipped to its bound; inf leaves it alone."""
    raw = np.array([[0.9, -30.0, -0.7, 1e5, 0.5],     # e1 90, e2 -60, s -70, d 2000, a 0.5
                    [0.1, 0.2, 0.3, -100.0, -1.0]])
    got = normalise_features(raw, SCALE, CLIP)
    want = np.array([[40.0, -60.0, -40.0, 2000.0, 0.5],
                     [10.0, 0.4, 30.0, -2.0, -1.0]])
    assert np.allclose(got, want, rtol=1e-12)
    assert np.allclose(normalise_features(raw, SCALE, 5.0)[0], [5.0, -5.0, -5.0, 5.0, 0.5])
    assert np.array_equal(normalise_features(raw, SCALE), raw / SCALE)


def test_bad_clip_is_refused_with_a_reason():
    """NaN, 0, negative bounds and a wrong count are refused; one bound broadcasts."""
    assert check_feature_clip(40).tolist() == [40.0] * OBS_DIM
    assert check_feature_clip([1, 2, 3, 4, math.inf]).tolist()[-1] == math.inf
    for bad, why in ((math.nan, '> 0'), (0.0, '> 0'), (-1.0, '> 0'), ([1.0, 2.0], '1 or 5'),
                     ('x', 'numbers')):
        with pytest.raises(ValueError, match=why):
            check_feature_clip(bad)
    with pytest.raises(ValueError, match='> 0'):
        CompensatorDesign(feature_clip=(40.0, 40.0, 0.0, 40.0, 40.0))
    w = ActorWeights.random()
    with pytest.raises(WeightError, match='feature_clip'):
        ActorWeights(w.layers, w.feature_scale, w.a_max, 0, np.full((2, OBS_DIM), np.nan))
    with pytest.raises(WeightError, match='feature_clip shape'):
        ActorWeights(w.layers, w.feature_scale, w.a_max, 0, np.full((2, 3), 40.0))


def test_default_off_is_the_old_computation_bit_for_bit():
    """No clip: the features are the old per-column division; format 1, scales folded in."""
    rng = np.random.default_rng(1)
    cols = [rng.normal(size=(64, 2)) * s for s in SCALE]
    old = np.stack([c / s for c, s in zip(cols, SCALE)], axis=-1)
    assert np.array_equal(features(*cols, SCALE), old)
    d = CompensatorDesign()
    assert d.feature_clip is None and d.to_dict()['feature_clip'] is None
    assert CompensatorDesign.from_dict({k: v for k, v in d.to_dict().items()
                                        if k != 'feature_clip'}) == d
    w = make_weights(agents(), d)
    assert w.feature_clip is None
    data, dims = w.to_flat()
    assert data[1] == FORMAT_VERSION
    assert dims == ActorWeights.expected_layout(OBS_DIM, 32, 64, 1)
    assert not any('feature_clip' in lbl for lbl, _, _ in dims)
    actors = NumpyActors(w)
    assert actors.clip is None
    assert np.array_equal(actors.W[0], np.block([
        [w.layers[0][0][0], np.zeros((32, OBS_DIM))],
        [np.zeros((32, OBS_DIM)), w.layers[1][0][0]]]) * actors.inv_scale)


def test_checkpoint_and_weight_message_round_trip_the_clip(tmp_path):
    """Checkpoint and flat vector carry the clip (format 2, inf kept); NaN in it is refused."""
    d = CompensatorDesign(feature_clip=CLIP)
    w = make_weights(agents(), d, version=5)
    assert w.design_clip() == CLIP
    other = ActorWeights(w.layers, w.feature_scale, w.a_max, 5,
                         [w.feature_clip[0], w.feature_clip[1] * 2.0])
    with pytest.raises(ValueError, match='different feature clips'):
        other.design_clip()  # not joint 0's standing for both
    data, dims = w.to_flat()
    assert data[1] == FORMAT_VERSION_CLIP
    assert dims == ActorWeights.expected_layout(OBS_DIM, 32, 64, 1, clip=True)
    back = ActorWeights.from_flat(data, dims)
    assert np.array_equal(back.feature_clip, w.feature_clip)
    path = str(tmp_path / 'clip.npz')
    save_checkpoint(path, w, {'config': {'design': d.to_dict()}})
    loaded, meta = load_checkpoint(path)
    assert np.array_equal(loaded.feature_clip, np.array([CLIP, CLIP]))
    assert CompensatorDesign.from_dict(meta['config']['design']) == d
    assert np.array_equal(loaded.to_flat()[0], data)
    bad = data.copy()
    bad[dims[2][2]] = np.nan  # j0/feature_clip, first entry
    assert 'feature_clip' in dims[2][0]
    with pytest.raises(WeightError, match='feature_clip'):
        ActorWeights.from_flat(bad, dims)
    inf_elsewhere = data.copy()
    inf_elsewhere[dims[3][2]] = np.inf  # j0/a_max
    with pytest.raises(WeightError, match='non-finite'):
        ActorWeights.from_flat(inf_elsewhere, dims)
    # A controller running clipped weights accepts clipped weight messages (same layout).
    gate = WeightGate(w, allow_unsigned=True)
    assert gate.check(data, dims).weights is not None
    assert WeightGate(make_weights(agents(), CompensatorDesign()),
                      allow_unsigned=True).check(data, dims).kind == 'shape'


def test_tick_applies_the_clip():
    """On the tick, a feature beyond its bound acts as the bound; inside, no change."""
    w = make_weights(agents(), CompensatorDesign(feature_clip=CLIP))
    plain = make_weights(agents(), CompensatorDesign())
    clipped, unclipped = NumpyActors(w), NumpyActors(plain)
    raw = np.array([0.9, 0.3, -0.8, 20.0, 0.1, 0.05, -0.2, 0.02, -10.0, -0.3])
    at_bound = raw.copy()
    at_bound[[0, 2]] = [0.4, -0.4]
    assert np.allclose(clipped.forward(raw), unclipped.forward(at_bound), atol=1e-12)
    assert not np.allclose(unclipped.forward(raw), unclipped.forward(at_bound), atol=1e-6)
    inside = raw.copy()
    inside[[0, 2]] = [0.1, -0.2]
    assert np.allclose(clipped.forward(inside), unclipped.forward(inside), atol=1e-12)
    batch = np.stack([raw, inside])
    assert np.allclose(clipped.forward(batch), [clipped.forward(raw), clipped.forward(inside)],
                       atol=1e-12)


@pytest.mark.parametrize('clip', [None, CLIP])
def test_tick_side_and_training_side_features_agree(clip):
    """
    From 1 rad off, tick by tick: the law's compensator sees the training arm's Gamma.

    The DDPG-NNFTSMC law with the compensator of the agents' weights (tick side, float64)
    and one :class:`VecArms` arm with the same design and torque limit (training side): the
    normalised features and the torque agree every tick, and the clip is active.
    """
    first, seen, env = tick_and_training_side(CompensatorDesign(feature_clip=clip))
    assert first[0, 0] == pytest.approx(100.0 if clip is None else 40.0)
    saturated = sum(int(np.any(np.abs(gamma[0, [0, 2]]) >= 40.0)) for _, gamma in seen)
    assert saturated > 0
    if clip is not None:
        assert np.abs(env.obs[..., [0, 2]]).max() <= 40.0


def test_replay_rows_use_the_clip():
    """Rows from the live loop / bags are normalised with the same clip."""
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(6, ROW))
    rows[:, 0] = 2.0  # joint 1 e1 = 2 rad
    bufs = [ReplayBuffer(10, OBS_DIM, 1, aux_dim=1) for _ in range(2)]
    add_rows_to_buffers(bufs, rows, SCALE, clip=np.asarray(CLIP))
    assert np.all(bufs[0].obs[:6, 0] == 40.0)
    plain = [ReplayBuffer(10, OBS_DIM, 1, aux_dim=1) for _ in range(2)]
    add_rows_to_buffers(plain, rows, SCALE)
    assert np.all(plain[0].obs[:6, 0] == 200.0)


def test_rl_stage_keeps_the_clip_and_refuses_a_mismatch():
    """The RL stage trains and returns clipped actors; a start with another clip is refused."""
    cfg = quick_rl_config(steps=200, validate_every=0)
    clipped = dataclasses.replace(cfg, base=dataclasses.replace(
        cfg.base, design=CompensatorDesign(feature_clip=CLIP)))
    start = make_weights(agents(), CompensatorDesign())  # unclipped start: allowed
    result = train_rl(clipped, start=start)
    assert result.weights.design_clip() == CLIP
    with pytest.raises(ValueError, match='feature_clip'):
        train_rl(cfg, start=result.weights)


def test_train_cli_feature_clip(tmp_path):
    """--feature-clip reaches the checkpoint's weights and design; bad bounds are refused."""
    out = tmp_path / 'ck.npz'
    assert train_main(['--warm-steps', '200', '--ddpg-steps', '0', '--n-envs', '4',
                       '--feature-clip', '40', '--output', str(out), '--no-eval',
                       '--quiet']) == 0
    weights, meta = load_checkpoint(str(out))
    assert weights.design_clip() == (40.0,) * OBS_DIM
    assert CompensatorDesign.from_dict(meta['config']['design']).feature_clip == (40.0,) * 5
    for bad in (['nan'], ['0'], ['-1'], ['40', '40']):
        with pytest.raises(ValueError, match='--feature-clip'):
            train_main(['--warm-steps', '10', '--feature-clip', *bad, '--output', str(out),
                        '--quiet'])
