"""WeightsWatch: when a weights subscription that stopped receiving is made anew."""

import math

from nnftsmc_ros.learning.compensator import ActorWeights, CompensatorDesign
from nnftsmc_ros.learning.weights_auth import generate_key, load_key, sign_layout, WeightGate
from nnftsmc_ros.learning.weights_watch import behind, WeightsWatch
import pytest

pytestmark = pytest.mark.unit


def test_behind_orders_epoch_then_version_and_unsigned_by_version():
    assert behind(None, (5, 1)) and not behind((5, 1), None)
    assert behind((5, 1), (5, 2)) and not behind((5, 2), (5, 2)) and not behind((5, 3), (5, 2))
    assert behind((5, 9), (6, 0))  # a newer trainer run
    assert not behind((6, 0), (5, 9))
    assert behind((-1, 3), (7, 4)) and not behind((-1, 4), (7, 4))  # unsigned: versions only


def test_requests_only_after_stale_after_while_behind():
    w = WeightsWatch(stale_after=2.0, backoff_max=30.0)
    w.on_weights((1, 10))
    assert not w.on_announce((1, 10), 0.0) and w.behind_for(0.0) == 0.0
    assert not w.on_announce((1, 11), 1.0)  # behind from t = 1 s
    assert not w.on_announce((1, 12), 2.9) and w.behind_for(2.9) == pytest.approx(1.9)
    assert w.on_announce((1, 12), 3.0) and w.requests == 1
    # The next request waits for the backoff (2 s, then 4, 8, ...) even if still behind.
    assert not w.on_announce((1, 13), 4.9)
    assert w.on_announce((1, 13), 5.0) and w.requests == 2
    assert not w.on_announce((1, 13), 8.9)
    assert w.on_announce((1, 13), 9.0) and w.requests == 3


def test_catching_up_resets_the_clock_and_the_backoff():
    w = WeightsWatch(stale_after=1.0, backoff_max=8.0)
    w.on_announce((1, 5), 0.0)
    assert w.on_announce((1, 5), 1.0) and w.backoff == 2.0
    w.on_weights((1, 5))  # the new subscription delivered it
    assert w.behind_since is None and w.backoff == 1.0
    assert not w.on_announce((1, 6), 10.0)
    w.on_weights((1, 6))  # arrived 10 ms later, as usual
    assert not w.on_announce((1, 6), 11.5) and w.requests == 1


def test_backoff_is_bounded():
    w = WeightsWatch(stale_after=1.0, backoff_max=4.0)
    w.on_announce((1, 1), 0.0)
    times = [t for t in range(1, 40) if w.on_announce((1, 1), float(t))]
    assert times == [1, 2, 4, 8, 12, 16, 20, 24, 28, 32, 36]


def test_an_older_delivery_does_not_undo_a_newer_one():
    w = WeightsWatch(stale_after=1.0)
    w.on_weights((1, 7))
    w.on_weights((1, 3))  # a stale copy, refused by the gate
    assert w.heard == (1, 7)
    assert not w.on_announce((1, 7), 0.0) and not w.on_announce((1, 7), 5.0)


def test_a_forged_status_stops_mattering_once_the_trainer_speaks_again():
    w = WeightsWatch(stale_after=1.0)
    w.on_weights((1, 7))
    w.on_announce((10 ** 18, 0), 0.0)
    assert w.on_announce((10 ** 18, 0), 1.0) and w.requests == 1
    for t in (2.0, 3.0, 10.0, 50.0):
        assert not w.on_announce((1, 7), t)
    assert w.requests == 1


@pytest.mark.parametrize('stale', [0.0, math.inf])
def test_disabled_never_requests(stale):
    w = WeightsWatch(stale_after=stale)
    assert not w.enabled
    w.on_announce((1, 1), 0.0)
    assert not any(w.on_announce((1, 1), float(t)) for t in range(1, 100))


@pytest.mark.parametrize('kw', [{'stale_after': -1.0}, {'stale_after': math.nan},
                                {'backoff_max': 0.0}, {'backoff_max': math.nan}])
def test_bad_parameters_are_refused(kw):
    with pytest.raises(ValueError, match='must be'):
        WeightsWatch(**kw)


def test_the_gate_names_only_authentic_messages(tmp_path):
    """WeightGate.heard: the (epoch, version) of the message last checked, if authentic."""
    w = ActorWeights.random(CompensatorDesign(), seed=0, version=4)
    key = load_key(generate_key(str(tmp_path / 'k')))
    other = load_key(generate_key(str(tmp_path / 'o')))
    gate = WeightGate(w, key)
    data, dims = w.to_flat()
    gate.check(data, sign_layout(other, data, dims, 'trainer', 9))
    assert gate.heard is None  # a wrong key is not a delivery of the trainer's weights
    gate.check(data, sign_layout(key, data, dims, 'trainer', 9))
    assert gate.heard == (9, 4) and gate.last == (9, 4)
    gate.check(data, sign_layout(key, data, dims, 'trainer', 9))
    assert gate.heard == (9, 4) and gate.counts['duplicate'] == 1  # refused, but delivered
    gate.check(data[:-1], dims)
    assert gate.heard is None
