"""Authenticated, sane weights: key files, the MAC and the controller's gate (plain pytest)."""

import os

from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros.learning.compensator import (ActorWeights, CompensatorDesign,
                                              default_checkpoint_path, load_checkpoint)
from nnftsmc_ros.learning.weights_auth import (AuthError, ensure_key, generate_key, load_key,
                                               sign_layout, split_auth, verify, WeightGate)
import numpy as np
import pytest

pytestmark = pytest.mark.unit

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def shipped():
    """Return the shipped checkpoint's weights."""
    return load_checkpoint(default_checkpoint_path())[0]


def signed(weights, key=KEY, trainer='trainer', epoch=1):
    """Return (data, dims) of weights signed with ``key``."""
    data, dims = weights.to_flat()
    return data, sign_layout(key, data, dims, trainer, epoch)


def gate(**kw):
    """Return a gate for the shipped network with KEY."""
    kw.setdefault('key', KEY)
    return WeightGate(shipped(), **kw)


def test_key_file_roundtrip_permissions_and_errors(tmp_path):
    """A generated key is 0600, 32 bytes; short, non-hex, open-to-others files are refused."""
    path = generate_key(str(tmp_path / 'k' / 'weights.key'))
    assert oct(os.stat(path).st_mode & 0o777) == '0o600' and len(load_key(path)) == 32
    assert not ensure_key(path)  # exists: kept
    with pytest.raises(FileExistsError):
        generate_key(path)
    assert load_key(generate_key(path, overwrite=True)) != KEY
    bad = tmp_path / 'bad.key'
    for text, mode, match in (('ab' * 8, 0o600, 'at least'), ('zz' * 40, 0o600, 'hex'),
                              ('ab' * 40, 0o644, 'group or others')):
        bad.write_text(text)
        os.chmod(bad, mode)
        with pytest.raises(AuthError, match=match):
            load_key(str(bad))
    with pytest.raises(AuthError, match='cannot read'):
        load_key(str(tmp_path / 'missing.key'))


def test_signed_weights_verify_and_tampering_fails():
    """The MAC covers the vector, the layout, the trainer id and the epoch."""
    data, dims = signed(shipped())
    weight_dims, trainer, epoch, _ = verify(KEY, data, dims)
    assert (trainer, epoch) == ('trainer', 1) and weight_dims == dims[:-1]
    label = dims[-1][0]
    tampered = [
        (data + np.eye(1, data.size, 100).ravel() * 1e-12, dims),  # one weight, one ulp-ish
        (data, dims[:-1] + [(label.replace('epoch=1', 'epoch=2'), 0, data.size)]),
        (data, dims[:-1] + [(label.replace('trainer=trainer', 'trainer=other'), 0,
                             data.size)]),
        (data, [dims[0], (dims[1][0], dims[1][1], dims[1][2] + 1)] + dims[2:]),
    ]
    for d, ds in tampered:
        with pytest.raises(AuthError, match='bad MAC'):
            verify(KEY, d, ds)
    with pytest.raises(AuthError, match='bad MAC'):
        verify(OTHER, data, dims)
    with pytest.raises(AuthError, match='unsigned'):
        verify(KEY, data, dims[:-1])
    with pytest.raises(AuthError, match='malformed'):
        split_auth(dims[:-1] + [('auth:hmac-sha256:v2;trainer=a;epoch=x;time=1;mac=00', 0, 1)])


def test_gate_refuses_forged_unsigned_wrong_key_and_counts():
    """Unsigned, wrong-key and forged messages change nothing; the legitimate one passes."""
    g = gate()
    w = shipped()
    forged = ActorWeights.random(CompensatorDesign(), seed=3, version=10 ** 9)
    data, dims = forged.to_flat()
    assert g.check(data, dims).kind == 'unsigned'  # version 1e9, no MAC
    assert g.check(*signed(forged, key=OTHER)).kind == 'bad_mac'
    d, ds = signed(w)
    assert g.check(d * 1.0001, ds).kind == 'bad_mac'
    assert not g.ready and g.last is None  # nothing above changed the state
    v = g.check(*signed(w))
    assert v.weights is not None and g.ready and v.kind == 'accepted'
    assert g.counts == {'unsigned': 1, 'bad_mac': 2}


def test_no_key_takes_nothing_unless_unsigned_is_allowed():
    """No key configured: refuse all by default; allow_unsigned takes unsigned ones."""
    w = shipped()
    assert WeightGate(w).check(*w.to_flat()).kind == 'no_key'
    assert WeightGate(w).check(*signed(w)).kind == 'no_key'
    g = WeightGate(w, allow_unsigned=True)
    assert g.check(*w.to_flat()).weights is not None and g.ready
    older = ActorWeights(w.layers, w.feature_scale, w.a_max, w.version - 1)
    assert g.check(*older.to_flat()).kind == 'stale'


def test_versions_cannot_lock_out_the_trainer():
    """Only authenticated (epoch, version) pairs count; a new epoch may restart versions."""
    g = gate(max_change=np.inf)
    w = shipped()
    big = ActorWeights(w.layers, w.feature_scale, w.a_max, 10 ** 9)
    data, dims = big.to_flat()
    for _ in range(3):
        assert g.check(data, dims).weights is None  # unauthenticated 1e9: ignored
    assert g.check(*signed(w, epoch=5)).weights is not None
    assert g.check(*signed(w, epoch=5)).kind == 'duplicate'  # latched copy again
    v7 = ActorWeights(w.layers, w.feature_scale, w.a_max, w.version + 7)
    assert g.check(*signed(v7, epoch=5)).weights is not None
    assert g.check(*signed(w, epoch=5)).kind == 'stale'  # older in the same run
    assert g.check(*signed(w, epoch=4)).kind == 'stale'  # an older run
    v0 = ActorWeights(w.layers, w.feature_scale, w.a_max, 0)
    assert g.check(*signed(v0, epoch=6)).weights is not None  # a restarted trainer
    assert g.last == (6, 0)


def test_insane_but_signed_weights_are_refused():
    """All-1e300 blocks, a_max = 1e6, a 10x wider network: refused even with a valid MAC."""
    w = shipped()
    g = gate()
    data, dims = w.to_flat()
    huge = data.copy()
    huge[8:] = 1e300  # every block after the header
    assert g.check(huge, sign_layout(KEY, huge, dims, 'trainer', 1)).kind == 'a_max'
    layers = [[(np.full_like(a, 1e300), np.full_like(b, 1e300)) for a, b in joint]
              for joint in w.layers]
    assert g.check(*signed(ActorWeights(layers, w.feature_scale, w.a_max, 9))).kind == \
        'parameter'
    loud = ActorWeights(w.layers, w.feature_scale, [1e6, 1e6], w.version + 1)
    assert g.check(*signed(loud)).kind == 'a_max'
    wide = ActorWeights.random(CompensatorDesign(), hidden=(320, 640), version=w.version + 1)
    assert g.check(*signed(wide)).kind == 'shape'
    assert not g.ready and sum(g.counts.values()) == 4


def test_action_check_against_recent_states():
    """A new actor far from the running one on the recent states is refused."""
    w = shipped()
    g = gate()
    rng = np.random.default_rng(0)
    recent = rng.normal(0.0, 0.01, (200, 10))
    recent[:, [3, 8]] *= 3000.0  # d_hat, N m
    assert g.check(*signed(w), recent=recent, running=w).weights is not None
    near = ActorWeights([[(a * 1.01, b) for a, b in j] for j in w.layers], w.feature_scale,
                        w.a_max, w.version + 1)
    assert g.check(*signed(near), recent=recent, running=w).weights is not None
    pushed = ActorWeights([j[:2] + [(j[2][0], j[2][1] + 3.0)] for j in w.layers],
                          w.feature_scale, w.a_max, w.version + 2)  # tanh near +1 everywhere
    v = g.check(*signed(pushed), recent=recent, running=near)
    assert v.kind == 'actions' and 'RMS' in v.reason
    from nnftsmc_ros.learning.compensator import NumpyActors
    u_near = NumpyActors(near).forward(recent)
    v = g.check(*signed(pushed), recent=recent, running=near, u_star=u_near)
    assert v.kind == 'actions' and 'u* worse' in v.reason  # far and worse against u*
    u_pushed = NumpyActors(pushed).forward(recent)
    v = g.check(*signed(pushed), recent=recent, running=near, u_star=u_pushed)
    assert v.weights is not None  # far, but closer to the hindsight u*: an improvement
    later = ActorWeights(w.layers, w.feature_scale, w.a_max, w.version + 3)
    assert g.check(*signed(later), recent=recent * np.inf, running=pushed).kind == \
        'actions'  # non-finite actions on the recent states


def _layout_strategy():
    label = st.text(min_size=0, max_size=40)
    size = st.integers(min_value=0, max_value=2 ** 32 - 1)
    return st.lists(st.tuples(label, size, size), max_size=20)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=60),
    st.integers(min_value=0, max_value=5000).map(lambda n: np.full(n, 1e300))),
    dims=_layout_strategy())
def test_fuzz_gate_never_raises_and_never_accepts_garbage(data, dims):
    """Random vectors and layouts: a verdict (refused), never an exception."""
    g = gate()
    v = g.check(data, dims)
    assert v.weights is None and not g.ready


@settings(max_examples=200, deadline=None)
@given(index=st.integers(min_value=0, max_value=2000),
       value=st.one_of(st.floats(), st.sampled_from([1e300, -1e300, 1e6, 0.0])),
       key=st.sampled_from([KEY, OTHER]))
def test_fuzz_one_altered_value(index, value, key):
    """A legitimate vector with one value changed is accepted only if unchanged and signed."""
    w = shipped()
    data, dims = w.to_flat()
    dims = sign_layout(key, data, dims, 'trainer', 1)
    changed = data.copy()
    changed[index % data.size] = value
    same = np.array_equal(changed, data)
    v = gate().check(changed, dims)
    assert (v.weights is not None) == (same and key == KEY)


def test_weights_key_tool(tmp_path, capsys):
    """``weights_key --output`` writes a usable key, refuses to overwrite without --force."""
    from nnftsmc_ros.tools.weights_key import main
    path = str(tmp_path / 'run' / 'weights.key')
    assert main(['--output', path]) == 0 and capsys.readouterr().out.strip() == path
    key = load_key(path)
    assert main(['--output', path]) == 1 and 'exists' in capsys.readouterr().err
    assert main(['--output', path, '--force']) == 0 and load_key(path) != key
