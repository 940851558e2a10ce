"""Transition batches name their actor and sequence number; the trainer counts losses (unit)."""

from nnftsmc_ros.learning.live import (pack_transitions, parse_source_label, ROW,
                                       source_label, transition_source,
                                       unpack_all_transitions)
from nnftsmc_ros.learning.online import ActorCounts, OnlineConfig, OnlineTrainer
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _rows(n, seed=0):
    return np.random.default_rng(seed).uniform(-0.5, 0.5, size=(n, ROW))


def _trainer():
    return OnlineTrainer(OnlineConfig(min_buffer=10 ** 6), epoch=1)


def test_source_label_round_trip_and_layout():
    data, dims = pack_transitions(_rows(3), '/arm0/controller', 7, '123')
    assert dims[2] == ('actor=/arm0/controller;session=123;seq=7', 0, 0)
    assert transition_source(dims) == ('/arm0/controller', '123', 7)
    assert np.array_equal(unpack_all_transitions(data, dims), _rows(3))
    legacy_data, legacy_dims = pack_transitions(_rows(3))  # no source: 2 dims, as before
    assert len(legacy_dims) == 2 and transition_source(legacy_dims) is None
    assert parse_source_label('actor=a;seq=4') == ('a', '', 4)


@pytest.mark.parametrize('label', ['actor=a', 'seq=1', 'actor=a;seq=-1', 'actor=a;seq=x',
                                   'actor=a;seq=1;extra=2', 'actor=a;actor=b;seq=1', 'junk'])
def test_malformed_source_is_rejected_whole(label):
    data, dims = pack_transitions(_rows(2))
    trainer = _trainer()
    ok, reason = trainer.add_message(data, dims + [(label, 0, 0)])
    assert not ok and ('transition source' in reason or 'sequence' in reason)
    assert trainer.counters['rejected'] == 1 and len(trainer.buffers[0]) == 0
    assert trainer.actors == {}


def test_bad_actor_id_refused_at_pack():
    with pytest.raises(ValueError):
        pack_transitions(_rows(1), 'a;b', 0)
    with pytest.raises(ValueError):
        source_label('a', -1)


def test_gap_counting_per_actor():
    trainer = _trainer()
    for seq in (0, 1, 2, 5, 6, 9):  # 3, 4, 7, 8 lost
        assert trainer.add_message(*pack_transitions(_rows(10, seq), 'a', seq, 's1'))[0]
    for seq in (0, 1, 2):
        trainer.add_message(*pack_transitions(_rows(4, seq), 'b', seq, 's2'))
    counts = trainer.status_dict()['actors']
    assert counts['a']['batches'] == 6 and counts['a']['rows'] == 60
    assert counts['a']['lost'] == 4 and counts['a']['last_seq'] == 9
    assert counts['b'] == {'batches': 3, 'rows': 12, 'lost': 0, 'sessions': 1,
                           'out_of_order': 0, 'last_seq': 2}
    assert trainer.lost_batches() == 4
    assert trainer.status_dict()['lost_batches'] == 4
    values = trainer.diagnostic_values()
    assert values['actor a lost'] == 4 and values['actor b batches'] == 3
    assert values['lost_batches'] == 4
    assert trainer.health()[0] == 1 and '4 transition batches lost' in trainer.health()[1]


def test_restart_is_a_new_session_not_a_loss():
    counts = ActorCounts()
    for seq in range(5):
        assert counts.add('t1', seq, 1) == 0
    assert counts.add('t2', 0, 1) == 0  # restarted actor: new session token, seq from 0
    assert counts.add('t2', 1, 1) == 0
    assert (counts.sessions, counts.lost) == (2, 0)
    assert counts.add('t3', 2, 1) == 2  # restarted, its first two batches missing
    assert counts.lost == 2 and counts.sessions == 3
    untokened = ActorCounts()
    for seq in (0, 1, 2, 0, 1, 3):  # without session tokens seq 0 starts a session
        untokened.add('', seq, 1)
    assert (untokened.sessions, untokened.lost) == (2, 1)


def test_out_of_order_counted_not_lost_twice():
    counts = ActorCounts()
    for seq in (0, 1, 3, 2, 3, 4):
        counts.add('s', seq, 1)
    assert counts.lost == 1 and counts.out_of_order == 2 and counts.last_seq == 4


def test_first_batches_missing_count_as_lost():
    trainer = _trainer()
    trainer.add_message(*pack_transitions(_rows(2), 'late', 3, 'x'))
    assert trainer.actors['late'].lost == 3


def test_unlabelled_batches_still_stored_and_counted():
    trainer = _trainer()
    ok, _ = trainer.add_message(*pack_transitions(_rows(20)))
    assert ok and trainer.unlabelled_batches == 1 and trainer.actors == {}
    assert len(trainer.buffers[0]) + len(trainer.holdout[0]) == 20
