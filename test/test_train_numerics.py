"""
``train`` pins its numerics: the same seed gives the same weights whatever the CPU picks.

Another CPU is played here by the variables through which the libraries pick their kernels
(``ATEN_CPU_CAPABILITY``: torch's kernels without AVX2, as on an older CPU; ``MKL_CBWR``:
MKL's automatic branch; ``NPY_DISABLE_CPU_FEATURES``: numpy without its AVX2 loops): a
short ``train`` run under them gives weights bit-identical to one under this machine's own
choice, and with ``--host-numerics`` (the libraries choose) the same two runs differ, so the
check can fail and the variables do matter.  The checkpoint's metadata says which numerics
were in force.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

from nnftsmc_ros.learning import numerics
import numpy as np
import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[1]
#: A short run: 8 arms, 300 warm-start and 100 DDPG ticks, no validation (about 5 s of CPU).
SHORT = ['--n-envs', '8', '--warm-steps', '300', '--ddpg-steps', '100', '--critic-warmup',
         '20', '--validate-every', '0', '--no-eval', '--quiet']
#: Another CPU, as far as the libraries can tell: torch's kernels without AVX2, MKL's AUTO
#: branch (on this AMD CPU MKL has no other but COMPATIBLE, the pinned one: its AVX2 or
#: SSE4_2 branches fall back to AUTO), numpy's AVX2 loops off.
OTHER_CPU = {'ATEN_CPU_CAPABILITY': 'default', 'MKL_CBWR': 'AUTO',
             'NPY_DISABLE_CPU_FEATURES': 'X86_V3'}


def train(path, *extra, env=None):
    """Run ``train`` in a fresh process (``env`` added); return (weights, metadata)."""
    full = {k: v for k, v in os.environ.items() if k not in numerics.PINNED_ENV}
    full.update(env or {})
    result = subprocess.run([sys.executable, '-m', 'nnftsmc_ros.tools.train', *SHORT,
                             '--output', str(path), *extra], cwd=str(REPO), env=full,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, (result.stdout[-2000:], result.stderr[-2000:])
    with np.load(path) as f:
        return f['data'].copy(), json.loads(str(f['metadata']))


@pytest.mark.processes
def test_pinned_training_gives_the_same_weights_under_another_cpu(tmp_path):
    """Pinned: bit-identical weights under this CPU's and another CPU's kernel choice."""
    here, meta_here = train(tmp_path / 'here.npz')
    other, meta_other = train(tmp_path / 'other.npz', env=OTHER_CPU)
    for meta in (meta_here, meta_other):
        assert meta['numerics']['pinned'] is True, meta['numerics']
        assert meta['numerics']['torch_cpu_capability'] == 'AVX2'
        assert meta['numerics']['mkl_cbwr_branch'] == 'COMPATIBLE'
        assert meta['numerics']['numpy_dispatch'] == []
    assert here.shape == other.shape and np.array_equal(here, other), \
        float(np.max(np.abs(here - other)))


@pytest.mark.processes
def test_host_numerics_differ_under_another_cpu(tmp_path):
    """--host-numerics: the same two runs give other weights (what the pin prevents)."""
    here, meta_here = train(tmp_path / 'here.npz', '--host-numerics')
    other, meta_other = train(tmp_path / 'other.npz', '--host-numerics', env=OTHER_CPU)
    assert meta_other['numerics']['torch_cpu_capability'] == 'DEFAULT'
    assert meta_other['numerics']['mkl_cbwr_branch'] == 'AUTO'
    assert meta_other['numerics']['pinned'] is False
    assert not np.array_equal(here, other)


def test_pin_sets_the_variables_only_before_numpy_and_torch(monkeypatch):
    """pin_environment: set in a fresh process, left alone once numpy or torch is loaded."""
    env = {}
    assert numerics.loaded() and numerics.pin_environment(env) is False and env == {}
    monkeypatch.delitem(sys.modules, 'numpy')
    monkeypatch.delitem(sys.modules, 'torch', raising=False)
    env = {'MKL_CBWR': 'AUTO', 'OTHER': '1'}
    assert numerics.pin_environment(env) is True
    assert env == dict(numerics.PINNED_ENV, OTHER='1')


def test_in_force_reads_this_process():
    """in_force names torch's kernels, MKL's branch and numpy's dispatch; is_pinned judges."""
    state = numerics.in_force()
    assert state['torch_cpu_capability'] in ('DEFAULT', 'AVX2', 'AVX512', 'AVX512_VNNI')
    assert state['mkl_cbwr_branch'] in set(numerics._MKL_BRANCHES.values()) | {'unknown'}
    assert numerics.is_pinned(numerics.PINNED_STATE)
    assert not numerics.is_pinned(dict(numerics.PINNED_STATE, mkl_cbwr_branch='OFF'))
    assert not numerics.is_pinned(dict(numerics.PINNED_STATE, numpy_dispatch=['X86_V3']))
    assert numerics.describe(numerics.PINNED_STATE) == 'torch AVX2, MKL COMPATIBLE, numpy baseline'
