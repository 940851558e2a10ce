"""The saturating rescale of the actor inputs (``CompensatorDesign.feature_squash='tanh'``)."""

import dataclasses
import math

from feature_test_utils import agents, CLIP, SCALE, tick_and_training_side
from nnftsmc_ros.learning.closed_loop_guard import mix
from nnftsmc_ros.learning.compensator import (ActorWeights, check_feature_squash,
                                              CompensatorDesign, FORMAT_VERSION_CLIP,
                                              FORMAT_VERSION_TANH, load_checkpoint,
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

TANH = CompensatorDesign(feature_clip=CLIP, feature_squash='tanh')


def test_tanh_against_hand_values():
    """Gamma = c tanh((raw / scale) / c); inf bounds leave a feature alone; slope 1 at 0."""
    raw = np.array([[0.9, -30.0, -0.7, 1e5, 0.5],     # x = 90, -60, -70, 2000, 0.5
                    [0.2, 0.2, 0.004, -100.0, -1.0]])  # x = 20, 0.4, 0.4, -2, -1
    got = normalise_features(raw, SCALE, CLIP, 'tanh')
    # 40 tanh(2.25) = 39.12104..., 40 tanh(-1.75) = -37.65502..., 40 tanh(0.5) = 18.48469...,
    # 40 tanh(0.01) = 0.39998667...
    want = np.array([[39.12104, -60.0, -37.65502, 2000.0, 0.5],
                     [18.48469, 0.4, 0.39998667, -2.0, -1.0]])
    assert np.allclose(got, want, rtol=0, atol=5e-5)
    assert got[1, 2] == pytest.approx(0.4, rel=1e-4)  # near 0: almost the identity
    assert 40.0 * math.tanh(0.01) < 0.4  # ... but not quite: not the hard clip
    hard = normalise_features(raw, SCALE, CLIP)
    assert hard[0, 0] == 40.0 and got[0, 0] < 40.0 and not np.allclose(got, hard)
    # One bound for all features: every |Gamma| <= c (< c unless tanh rounds to 1).
    all5 = normalise_features(raw, SCALE, 5.0, 'tanh')
    assert np.all(np.abs(all5) <= 5.0) and 4.99 < all5[1, 0] < 5.0
    assert all5[0, 0] == pytest.approx(5.0 * math.tanh(18.0))
    assert all5[1, 3] == pytest.approx(5.0 * math.tanh(-0.4))
    # Large inputs stay finite (no inf * 0).
    assert np.all(np.isfinite(normalise_features(np.full(5, 1e300), SCALE, CLIP, 'tanh')[
        [0, 2]]))
    with pytest.raises(ValueError, match='squash'):
        normalise_features(raw, SCALE, CLIP, 'sigmoid')


def test_bad_squash_is_refused_with_a_reason():
    """An unknown squash, or tanh without a bound, is refused; 'clip' means the hard clip."""
    assert check_feature_squash('clip', CLIP) is None
    assert check_feature_squash(None) is None
    assert check_feature_squash('tanh', CLIP) == 'tanh'
    with pytest.raises(ValueError, match='clip or tanh'):
        check_feature_squash('sigmoid', CLIP)
    with pytest.raises(ValueError, match='needs a bound'):
        CompensatorDesign(feature_squash='tanh')
    assert CompensatorDesign(feature_clip=CLIP, feature_squash='clip') == CompensatorDesign(
        feature_clip=CLIP)
    w = ActorWeights.random()
    with pytest.raises(WeightError, match='needs a bound'):
        ActorWeights(w.layers, w.feature_scale, w.a_max, 0, None, 'tanh')


def test_default_and_hard_clip_messages_keep_their_format():
    """Without the squash, format 1 (no clip) and format 2 (clip) are unchanged."""
    plain = make_weights(agents(), CompensatorDesign())
    assert plain.feature_squash is None and plain.to_flat()[0][1] == 1
    hard = make_weights(agents(), CompensatorDesign(feature_clip=CLIP))
    data, dims = hard.to_flat()
    assert data[1] == FORMAT_VERSION_CLIP
    assert [lbl for lbl, _, _ in dims if 'feature_' in lbl and 'scale' not in lbl] == [
        'j0/feature_clip:5', 'j1/feature_clip:5']
    assert ActorWeights.from_flat(data, dims).feature_squash is None
    assert CompensatorDesign().to_dict()['feature_squash'] is None
    old = {k: v for k, v in TANH.to_dict().items() if k != 'feature_squash'}
    assert CompensatorDesign.from_dict(old) == CompensatorDesign(feature_clip=CLIP)


def test_checkpoint_and_weight_message_round_trip_the_squash(tmp_path):
    """Format 3 with feature_tanh blocks; checkpoint, flat vector and design carry it."""
    w = make_weights(agents(), TANH, version=7)
    assert w.feature_squash == 'tanh' and w.design_clip() == CLIP
    data, dims = w.to_flat()
    assert data[1] == FORMAT_VERSION_TANH
    assert dims == ActorWeights.expected_layout(OBS_DIM, 32, 64, 1, clip=True, squash='tanh')
    assert dims[2][0] == 'j0/feature_tanh:5'
    back = ActorWeights.from_flat(data, dims)
    assert back.feature_squash == 'tanh'
    assert np.array_equal(back.feature_clip, w.feature_clip)
    # The same numbers labelled as a hard clip (format 2 dims) are refused.
    hard_dims = ActorWeights.expected_layout(OBS_DIM, 32, 64, 1, clip=True)
    with pytest.raises(WeightError, match='layout dim'):
        ActorWeights.from_flat(data, hard_dims)
    as_hard = data.copy()
    as_hard[1] = FORMAT_VERSION_CLIP
    assert ActorWeights.from_flat(as_hard, hard_dims).feature_squash is None
    nan = data.copy()
    nan[dims[2][2]] = np.nan
    with pytest.raises(WeightError, match='feature_tanh'):
        ActorWeights.from_flat(nan, dims)
    path = str(tmp_path / 'tanh.npz')
    save_checkpoint(path, w, {'config': {'design': TANH.to_dict()}})
    loaded, meta = load_checkpoint(path)
    assert loaded.feature_squash == 'tanh'
    assert np.array_equal(loaded.to_flat()[0], data)
    assert CompensatorDesign.from_dict(meta['config']['design']) == TANH
    # Mixing joints (the online guard) keeps the transform.
    assert mix(w, make_weights(agents(3), TANH), {0}).feature_squash == 'tanh'


def test_gate_refuses_a_transform_mismatch():
    """A controller takes tanh weights only if it runs tanh weights, and the other way round."""
    tanh_w = make_weights(agents(), TANH)
    hard_w = make_weights(agents(), CompensatorDesign(feature_clip=CLIP))
    tanh_msg, hard_msg = tanh_w.to_flat(), hard_w.to_flat()
    assert tanh_msg[0].size == hard_msg[0].size  # same size: the size check cannot tell
    ok = WeightGate(tanh_w, allow_unsigned=True).check(*tanh_msg)
    assert ok.weights is not None and ok.weights.feature_squash == 'tanh'
    for running, msg in ((hard_w, tanh_msg), (tanh_w, hard_msg)):
        gate = WeightGate(running, allow_unsigned=True)
        verdict = gate.check(*msg)
        assert verdict.weights is None and verdict.kind == 'shape'
        assert 'input transform' in verdict.reason
        assert gate.counts == {'shape': 1}
    plain = WeightGate(make_weights(agents(), CompensatorDesign()), allow_unsigned=True)
    assert plain.check(*tanh_msg).kind == 'shape'


def test_tick_applies_the_squash():
    """On the tick, the actor sees c tanh(x / c): the unbounded actor fed squashed inputs."""
    w = make_weights(agents(), TANH)
    plain = make_weights(agents(), CompensatorDesign())
    squashed, unbounded = NumpyActors(w), NumpyActors(plain)
    raw = np.array([0.9, 0.3, -0.8, 20.0, 0.1, 0.05, -0.2, 0.02, -10.0, -0.3])
    by_hand = raw.copy()
    for i in (0, 2, 5, 7):  # e1 and s of both joints: x -> 40 tanh(x / 40), back to raw
        by_hand[i] = 40.0 * math.tanh(raw[i] / 0.01 / 40.0) * 0.01
    assert np.allclose(squashed.forward(raw), unbounded.forward(by_hand), atol=1e-12)
    assert not np.allclose(squashed.forward(raw), unbounded.forward(raw), atol=1e-6)
    hard = NumpyActors(make_weights(agents(), CompensatorDesign(feature_clip=CLIP)))
    assert not np.allclose(squashed.forward(raw), hard.forward(raw), atol=1e-6)
    batch = np.stack([raw, by_hand])
    assert np.allclose(squashed.forward(batch),
                       [squashed.forward(raw), squashed.forward(by_hand)], atol=1e-12)


def test_tick_side_and_training_side_agree_with_tanh():
    """
    From 1 rad off, tick by tick: the law's compensator sees the training arm's Gamma.

    As the clip's test: DDPG-NNFTSMC with the compensator (tick side, float64) against one
    :class:`VecArms` arm (training side) with the tanh design; Gamma and torque agree every
    tick, and the squash is active (|Gamma| beyond 20 but below the bound 40).
    """
    first, seen, env = tick_and_training_side(TANH)
    assert first[0, 0] == pytest.approx(40.0 * math.tanh(2.5))
    differs = sum(int(not np.allclose(gamma, normalise_features(raw, SCALE, CLIP), atol=1e-3))
                  for raw, gamma in seen)
    squashed = sum(int(np.any(np.abs(gamma[0, [0, 2]]) > 20.0)) for _, gamma in seen)
    assert squashed > 0 and differs > 0  # not the hard clip
    assert np.abs(env.obs[..., [0, 2]]).max() < 40.0


def test_replay_rows_use_the_squash():
    """Rows from the live loop / bags are normalised with the same squash."""
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(6, ROW))
    rows[:, 0] = 2.0  # joint 1 e1 = 2 rad: x = 200
    bufs = [ReplayBuffer(10, OBS_DIM, 1, aux_dim=1) for _ in range(2)]
    add_rows_to_buffers(bufs, rows, SCALE, clip=np.asarray(CLIP), squash='tanh')
    assert np.allclose(bufs[0].obs[:6, 0], 40.0 * math.tanh(5.0))
    assert np.all(bufs[0].obs[:6, 0] < 40.0)


def test_rl_stage_keeps_the_squash_and_refuses_a_mismatch():
    """The RL stage returns tanh actors; a start with the hard clip (same bound) is refused."""
    cfg = quick_rl_config(steps=200, validate_every=0)
    with_tanh = dataclasses.replace(cfg, base=dataclasses.replace(cfg.base, design=TANH))
    result = train_rl(with_tanh, start=make_weights(agents(), CompensatorDesign()))
    assert result.weights.feature_squash == 'tanh' and result.weights.design_clip() == CLIP
    hard = make_weights(agents(), CompensatorDesign(feature_clip=CLIP))
    with pytest.raises(ValueError, match='feature_squash'):
        train_rl(with_tanh, start=hard)


def test_train_cli_feature_squash(tmp_path):
    """--feature-squash tanh reaches the checkpoint; without --feature-clip it is refused."""
    out = tmp_path / 'ck.npz'
    assert train_main(['--warm-steps', '200', '--ddpg-steps', '0', '--n-envs', '4',
                       '--feature-clip', '40', '--feature-squash', 'tanh', '--output',
                       str(out), '--no-eval', '--quiet']) == 0
    weights, meta = load_checkpoint(str(out))
    assert weights.feature_squash == 'tanh' and weights.design_clip() == (40.0,) * OBS_DIM
    assert CompensatorDesign.from_dict(meta['config']['design']).feature_squash == 'tanh'
    with pytest.raises(ValueError, match='--feature-squash'):
        train_main(['--warm-steps', '10', '--feature-squash', 'tanh', '--output', str(out),
                    '--quiet'])


def test_online_trainer_keeps_the_squash_of_its_checkpoint(tmp_path):
    """An OnlineTrainer from tanh weights keeps tanh: design, replay rows, published weights."""
    from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer
    path = str(tmp_path / 'tanh.npz')
    save_checkpoint(path, make_weights(agents(), TANH, version=3))
    trainer = OnlineTrainer(OnlineConfig(), checkpoint_in=path)
    assert trainer.design.feature_squash == 'tanh' and trainer.design.feature_clip == CLIP
    assert trainer.squash == 'tanh'
    assert trainer.weights().feature_squash == 'tanh'
    assert trainer.training_weights().to_flat()[0][1] == FORMAT_VERSION_TANH
