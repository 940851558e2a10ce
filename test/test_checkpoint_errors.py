"""Any bad checkpoint file raises WeightError with one line, nothing else (hypothesis fuzz)."""

import os

from hypothesis import given, HealthCheck, settings, strategies as st
from nnftsmc_ros.learning.compensator import (default_checkpoint_path, load_checkpoint,
                                              WeightError)
import numpy as np
import pytest

GOOD = default_checkpoint_path()
pytestmark = [pytest.mark.unit,
              pytest.mark.skipif(GOOD is None, reason='no shipped checkpoint')]


def _good_bytes():
    with open(GOOD, 'rb') as f:
        return f.read()


def _load(tmp_path, content, name='c.npz'):
    path = os.path.join(str(tmp_path), name)
    with open(path, 'wb') as f:
        f.write(content)
    try:
        return load_checkpoint(path)
    except WeightError as exc:
        assert '\n' not in str(exc) and path in str(exc)
        return None


def test_named_bad_files(tmp_path):
    data = _good_bytes()
    assert _load(tmp_path, data) is not None
    for content in (b'', data[:len(data) // 2], data[:100], os.urandom(300), b'hello'):
        assert _load(tmp_path, content) is None
    npy = os.path.join(str(tmp_path), 'a.npy')
    np.save(npy, np.arange(4.0))
    with pytest.raises(WeightError, match='not an .npz archive'):
        load_checkpoint(npy)
    with pytest.raises(WeightError, match='IsADirectoryError'):
        load_checkpoint(str(tmp_path))
    with pytest.raises(WeightError, match='FileNotFoundError'):
        load_checkpoint(os.path.join(str(tmp_path), 'missing.npz'))


@settings(max_examples=100, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 200_000), flips=st.lists(st.tuples(st.integers(0, 200_000),
                                                             st.integers(0, 255)), max_size=4))
def test_truncated_or_corrupted(tmp_path, cut, flips):
    data = bytearray(_good_bytes())
    data = data[:cut % (len(data) + 1)]
    for where, byte in flips:
        if data:
            data[where % len(data)] = byte
    weights = _load(tmp_path, bytes(data))
    if weights is not None:  # what still loads is valid: finite, the right shapes
        weights[0].validate()
