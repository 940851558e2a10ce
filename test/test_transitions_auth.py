"""Signed transition batches, their admission by the trainer, bounded tables, fresh weights."""

import time

from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_checkpoint
from nnftsmc_ros.learning.live import pack_transitions, ROW
from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer, STATUS_ACTORS
from nnftsmc_ros.learning.weights_auth import (AuthError, sign_layout, verify,
                                               verify_transitions, WeightGate)
import numpy as np
import pytest

pytestmark = pytest.mark.unit

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def rows(n, value=0.0):
    """Return n transition rows, in bounds."""
    return np.full((n, ROW), value)


def trainer(**config):
    """Return an OnlineTrainer that requires batches signed with KEY."""
    return OnlineTrainer(OnlineConfig(**config), key=KEY)


def test_transition_mac_covers_rows_source_and_time():
    data, dims = pack_transitions(rows(3, 0.1), '/arm0/controller', 4, 's1', key=KEY,
                                  stamp_ns=123)
    batch_dims, stamp = verify_transitions(KEY, data, dims)
    assert stamp == 123 and batch_dims == dims[:3]
    label = dims[3][0]
    forged = [
        (data + np.eye(1, data.size, 7).ravel() * 1e-9, dims),  # one value
        (data, dims[:2] + [(dims[2][0].replace('seq=4', 'seq=5'), 0, 0)] + dims[3:]),
        (data, dims[:2] + [(dims[2][0].replace('arm0', 'arm1'), 0, 0)] + dims[3:]),
        (data, dims[:3] + [(label.replace('time=123', 'time=124'), 0, data.size)]),
    ]
    for d, ds in forged:
        with pytest.raises(AuthError, match='bad MAC'):
            verify_transitions(KEY, d, ds)
    with pytest.raises(AuthError, match='bad MAC'):
        verify_transitions(OTHER, data, dims)
    with pytest.raises(AuthError, match='unsigned'):
        verify_transitions(KEY, data, dims[:3])
    # a weight MAC is no transition MAC (another domain string, another label)
    w, _ = load_checkpoint(default_checkpoint_path())
    wd, wdims = w.to_flat()
    with pytest.raises(AuthError, match='malformed'):
        verify_transitions(KEY, wd, sign_layout(KEY, wd, wdims, 'trainer', 1))


def test_trainer_refuses_unsigned_forged_replayed_and_old_batches():
    t = trainer()
    now = time.time_ns()
    ok, why = t.add_message(*pack_transitions(rows(10), 'a', 0, 's1'))
    assert not ok and 'unsigned' in why
    ok, _ = t.add_message(*pack_transitions(rows(10), 'a', 0, 's1', key=OTHER))
    assert not ok
    genuine = pack_transitions(rows(10), 'a', 0, 's1', key=KEY, stamp_ns=now)
    assert t.add_message(*genuine, now_ns=now)[0]
    assert not t.add_message(*genuine, now_ns=now)[0]  # the same batch again
    assert t.add_message(*pack_transitions(rows(10), 'a', 2, 's1', key=KEY, stamp_ns=now + 1),
                         now_ns=now)[0]
    assert not t.add_message(*pack_transitions(rows(10), 'a', 1, 's1', key=KEY,
                                               stamp_ns=now + 2), now_ns=now)[0]  # reordered
    assert not t.add_message(*pack_transitions(rows(10), 'a', 9, 's0', key=KEY,
                                               stamp_ns=now - 10), now_ns=now)[0]  # old session
    assert t.add_message(*pack_transitions(rows(10), 'a', 0, 's2', key=KEY,
                                           stamp_ns=now + 3), now_ns=now)[0]  # restarted actor
    for stamp in (now - 31e9, now + 31e9):  # outside transitions_max_age (30 s)
        assert not t.add_message(*pack_transitions(rows(10), 'b', 0, 's', key=KEY,
                                                   stamp_ns=int(stamp)), now_ns=now)[0]
    unlabelled_data, unlabelled_dims = pack_transitions(rows(10))
    assert not t.add_message(unlabelled_data, unlabelled_dims, now_ns=now)[0]
    c = t.counters
    assert (c['refused_unsigned'], c['refused_bad_mac'], c['refused_replayed'],
            c['refused_expired']) == (2, 1, 3, 2)
    assert c['accepted'] == 3 and c['rejected'] == 8
    assert len(t.buffers[0]) + len(t.holdout[0]) == 30  # the three genuine batches only
    status = t.status_dict()
    assert status['refused']['replayed'] == 3 and status['actors']['a']['out_of_order'] == 3
    assert status['actors']['a']['lost'] == 1  # seq 1 never taken


def test_no_key_refuses_everything_unless_unsigned_allowed():
    strict = OnlineTrainer(OnlineConfig(), key=None, require_signed=True)
    assert not strict.add_message(*pack_transitions(rows(5), 'a', 0, 's'))[0]
    assert strict.counters['refused_no_key'] == 1
    loose = OnlineTrainer(OnlineConfig())  # in-process use: nothing to check
    assert loose.add_message(*pack_transitions(rows(5), 'a', 0, 's'))[0]
    assert loose.add_message(*pack_transitions(rows(5), 'a', 1, 's', key=KEY))[0]


def test_actor_table_and_status_stay_bounded():
    t = OnlineTrainer(OnlineConfig(max_actors=8), require_signed=False)
    for i in range(100):
        t.add_message(*pack_transitions(rows(0), f'id{i}', 3, 's'))
    assert len(t.actors) == 8 and t.counters['actors_evicted'] == 92
    assert list(t.actors) == [f'id{i}' for i in range(92, 100)]  # the most recent
    assert t.lost_batches() == 300  # each came at seq 3: 3 lost, evicted ones included
    wide = OnlineTrainer(OnlineConfig(max_actors=100), require_signed=False)
    for i in range(100):
        wide.add_message(*pack_transitions(rows(0), f'id{i}', 0, 's'))
    status = wide.status_dict()
    assert len(status['actors']) == STATUS_ACTORS and status['actors_tracked'] == 100
    per_actor = [k for k in wide.diagnostic_values() if k.startswith('actor ')]
    assert len(per_actor) == 4 * STATUS_ACTORS
    with pytest.raises(ValueError, match='max_actors'):
        OnlineConfig(max_actors=0).validate()


def test_weight_gate_takes_only_fresh_signatures():
    w, _ = load_checkpoint(default_checkpoint_path())
    data, dims = w.to_flat()
    now = time.time_ns()
    gate = WeightGate(w, KEY, max_age=30.0)
    for stamp in (now - 3600 * 10**9, now + 60 * 10**9):  # a bag of an hour ago; a skew
        v = gate.check(data, sign_layout(KEY, data, dims, 'trainer', 5, stamp), now_ns=now)
        assert v.kind == 'expired' and not gate.ready, v.reason
    assert gate.check(data, sign_layout(KEY, data, dims, 'trainer', 5, now - 10**9),
                      now_ns=now).weights is not None
    again = gate.check(data, sign_layout(KEY, data, dims, 'trainer', 5, now), now_ns=now)
    assert again.kind == 'duplicate'  # the trainer's heartbeat: the same version re-signed
    assert verify(KEY, data, sign_layout(KEY, data, dims, 'trainer', 5, 42))[3] == 42


def test_own_rows_bound_what_a_poisoning_source_moves():
    """
    guard_own_rows: rows of the trainer's own rollouts, which no source feeds, judge too.

    A source holding the key sends the shipped actor's rows with u* shifted by +0.6: the
    plain bc guard (held-out rows of the same stream) publishes the poisoned actors, the
    own rows refuse them; honest rows are still published.
    """
    from nnftsmc_ros.harness.poison_probe import episode_rows, poison
    honest = episode_rows(steps=1500)
    small = {'min_buffer': 500, 'batch_size': 64, 'publish_every': 50, 'warm_updates': 400,
             'critic_warmup': 100, 'guard_draws': 2, 'guard_window': 0.5}

    def run(rows, own):
        t = OnlineTrainer(OnlineConfig(guard_own_rows=own, **small),
                          checkpoint_in=default_checkpoint_path(), key=KEY)
        for k in range(0, len(rows), 500):
            assert t.add_message(*pack_transitions(rows[k:k + 500], 'a', k, 's', key=KEY))[0]
        t.train_steps(400)
        return t
    poisoned = poison(honest, 0.6)
    assert sum(run(poisoned, own=False).guard_accepted) >= 2  # main's guard: published
    guarded = run(poisoned, own=True)
    assert guarded.guard_accepted == [0, 0] and sum(guarded.guard_rejected) >= 2
    assert guarded.version == guarded.base_version
    assert guarded.guard_log[-1]['j1']['own_rms'] > guarded.own_rows_start[0] + 0.05
    assert sum(run(honest, own=True).guard_accepted) >= 1
