"""The online trainer survives bad transitions and failing steps; restarts never go back."""

import json

from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros.learning.compensator import (ActorWeights, CompensatorDesign, load_checkpoint,
                                              save_checkpoint)
from nnftsmc_ros.learning.live import check_rows, pack_transitions, ROW
from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer, starting_point
import numpy as np
import pytest
import torch

pytestmark = pytest.mark.unit

SMALL = OnlineConfig(min_buffer=64, batch_size=32, warm_updates=20, critic_warmup=5,
                     publish_every=10, buffer_size=5000, holdout_size=500)


def good_rows(n, seed=0):
    """Return n plausible transition rows (errors of a few mrad, bounded actions)."""
    rng = np.random.default_rng(seed)
    rows = rng.normal(0.0, 0.005, (n, ROW))
    rows[:, [3, 8, 15, 20]] *= 5000.0  # d_hat, N m
    return rows


def finite_published(trainer):
    """Return whether every published actor parameter is finite."""
    flat = trainer.weights().to_flat()[0]
    return bool(np.all(np.isfinite(flat)))


def test_one_message_of_1e300_is_dropped_and_training_goes_on():
    """The message that made the trainer exit 1: its rows never reach the buffers."""
    published = []
    trainer = OnlineTrainer(SMALL, on_publish=published.append)
    ok, reason = trainer.add_message(*pack_transitions(np.full((50, ROW), 1e300)))
    assert ok and 'dropped' in reason
    assert trainer.counters['out_of_bounds_rows'] == 50 and len(trainer.buffers[0]) == 0
    trainer.add_message(*pack_transitions(good_rows(200)))
    assert trainer.step(40) == 40 and trainer.updates == 40
    assert np.isfinite(trainer.last_loss) and finite_published(trainer)
    assert published and all(np.all(np.isfinite(w.to_flat()[0])) for w in published)
    for buf in trainer.buffers + trainer.holdout:
        assert np.all(np.abs(buf.obs[:len(buf)]) < 1e6)


def test_nonfinite_loss_restores_the_agents_and_is_counted():
    """A NaN in the replay (bypassing validation) gives a NaN loss: counted, not published."""
    trainer = OnlineTrainer(SMALL)
    trainer.add_rows(good_rows(300))
    assert trainer.step(10) == 10
    before = trainer.weights().to_flat()[0]
    buf = trainer.buffers[0]
    buf.obs[:len(buf)] = np.nan
    assert trainer.step(10) == 0
    assert trainer.counters['nonfinite_losses'] == 1 and trainer.counters['restored'] == 1
    assert trainer.updates == 10 and np.array_equal(trainer.weights().to_flat()[0], before)
    assert trainer.health()[0] == 2
    status = json.loads(json.dumps(trainer.status_dict(), allow_nan=False))
    assert status['nonfinite_losses'] == 1


def test_exceptions_in_a_step_are_caught_and_training_resumes(monkeypatch):
    """An exception out of a step is counted and reported; the next burst trains."""
    trainer = OnlineTrainer(SMALL)
    trainer.add_rows(good_rows(300))

    def boom(n):
        raise RuntimeError('simulated failure')
    original = trainer.buffers[0].sample
    monkeypatch.setattr(trainer.buffers[0], 'sample', boom)
    assert trainer.step(5) == 0
    assert trainer.counters['training_errors'] == 1
    assert 'simulated failure' in trainer.status_dict()['last_error']
    monkeypatch.setattr(trainer.buffers[0], 'sample', original)
    assert trainer.step(5) == 5 and trainer.updates == 5


@pytest.mark.parametrize('guard', ['off', 'bc'])
def test_guard_never_accepts_a_nonfinite_actor(guard):
    """Whatever the guard, a candidate with NaN parameters is refused and rolled back."""
    trainer = OnlineTrainer(OnlineConfig(**{**SMALL.__dict__, 'guard': guard}))
    trainer.add_rows(good_rows(300))
    trainer.step(30)  # into the DDPG phase
    with torch.no_grad():
        next(trainer.agents[0].actor.parameters()).fill_(float('nan'))
    trainer.updates += 10
    trainer.guard_check()
    assert trainer.guard_nonfinite[0] == 1 and finite_published(trainer)
    assert all(np.all(np.isfinite(p.detach().numpy()))
               for p in trainer.agents[0].actor.parameters())  # rolled back


def test_status_json_is_strict_with_nan_loss():
    """Before any update the loss is NaN: the status has null, json.dumps(allow_nan=False)."""
    trainer = OnlineTrainer(SMALL)
    text = json.dumps(trainer.status_dict(), allow_nan=False)
    assert json.loads(text)['loss'] is None


def _save(path, version, epoch):
    w = ActorWeights.random(CompensatorDesign(), seed=version, version=version)
    save_checkpoint(str(path), w, {'epoch': epoch})
    return w


def test_restart_from_an_older_checkpoint_in_continues_upward(tmp_path):
    """checkpoint_in older than checkpoint_out: resume from checkpoint_out, never overwrite."""
    cin, cout = tmp_path / 'in.npz', tmp_path / 'out.npz'
    _save(cin, 100, 5)
    newest = _save(cout, 500, 7)
    weights, base, epoch, notes = starting_point(str(cin), str(cout))
    assert base == 500 and epoch == 7 and 'resuming' in notes[0]
    assert np.array_equal(weights.to_flat()[0], newest.to_flat()[0])
    published = []
    trainer = OnlineTrainer(SMALL, str(cin), str(cout), on_publish=published.append)
    assert trainer.version == 500 and trainer.epoch > 7
    trainer.publish()
    saved, meta = load_checkpoint(str(cout))
    assert saved.version == 500 and meta['epoch'] == trainer.epoch
    assert np.allclose(saved.to_flat()[0], newest.to_flat()[0], atol=1e-6)  # float32 actors
    trainer.add_rows(good_rows(300))
    trainer.step(20)
    assert load_checkpoint(str(cout))[0].version >= 500
    assert all(w.version >= 500 for w in published)
    # Without resume_newest: checkpoint_in's actors, versions still above checkpoint_out's.
    other = OnlineTrainer(OnlineConfig(resume_newest=False), str(cin), str(cout))
    assert other.version == load_checkpoint(str(cout))[0].version
    # A corrupt checkpoint_out is reported and will be overwritten.
    cout.write_bytes(b'not a checkpoint')
    assert 'unreadable' in starting_point(str(cin), str(cout))[3][0]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                       min_size=0, max_size=4 * ROW),
       n=st.integers(min_value=-3, max_value=10),
       label=st.sampled_from(['transition', 'x', '']),
       row_label=st.sampled_from(['ddpg_transition_v1', 'other']),
       stride=st.integers(min_value=0, max_value=300))
def test_fuzz_transition_messages(values, n, label, row_label, stride):
    """Any message content: no exception; only finite, bounded rows are stored."""
    trainer = FUZZ_TRAINER
    before = len(trainer.buffers[0]) + len(trainer.holdout[0])
    dims = [(label, n, stride), (row_label, ROW, ROW)]
    ok, _ = trainer.add_message(values, dims)
    stored = len(trainer.buffers[0]) + len(trainer.holdout[0]) - before
    if not ok:
        assert stored == 0
    else:
        rows = np.asarray(values).reshape(-1, ROW)
        assert stored == int(check_rows(rows)[0].sum())
    for buf in trainer.buffers:
        assert np.all(np.isfinite(buf.obs[:len(buf)])) and np.all(np.isfinite(buf.aux[:len(buf)]))


@settings(max_examples=100, deadline=None)
@given(rows=st.lists(st.lists(st.one_of(st.floats(-2.0, 2.0), st.sampled_from(
    [1e300, -1e300, float('nan'), float('inf'), 1e5, 11.0])), min_size=ROW, max_size=ROW),
    min_size=1, max_size=5))
def test_fuzz_rows_check(rows):
    """check_rows keeps exactly the finite rows within ROW_BOUNDS."""
    from nnftsmc_ros.learning.live import ROW_BOUNDS
    rows = np.array(rows)
    good, nonfinite, bounds = check_rows(rows)
    for row, ok in zip(rows, good):
        assert ok == bool(np.all(np.isfinite(row)) and np.all(np.abs(row) <= ROW_BOUNDS + 1e-9))
    assert nonfinite + bounds + good.sum() == len(rows)


FUZZ_TRAINER = OnlineTrainer(SMALL)
