"""
Pinned numerics of headless training: one seed, the same weights on any x86-64 CPU with AVX2.

Training is seeded and single-threaded, yet the libraries under it pick their kernels by the
CPU they run on, and a float result that differs in its last bit grows, over thousands of
gradient steps, into different weights (0.366 apart between two machines of this project's
kind; ``doc/results.md``, "Reproducible training").  Measured here (a short run,
one setting changed at a time), what changes the weights:

- torch's CPU kernels (ATen's vectorised elementwise ops and reductions), chosen by the
  widest vector unit (AVX2 here, AVX-512 on other CPUs): ``ATEN_CPU_CAPABILITY``;
- MKL's sgemm under ``nn.Linear``, whose code path depends on the CPU's make and model:
  ``MKL_CBWR`` (only its ``COMPATIBLE`` branch gives the same results on Intel and AMD CPUs;
  ``AVX2`` falls back to the automatic branch on AMD).

The thread count stays the training's own setting (``TrainConfig.threads``, 1 by default;
another count may split sums differently, not measured here).

What does not change them here: numpy's dispatch between its baseline (x86-64-v2) and AVX2
loops, and oneDNN's instruction set (oneDNN is not on the path).  numpy's AVX-512 loops
(SVML, for the float64 sin, cos, exp and power of the plant and the law) could not be tried
on this CPU: they are switched off like the rest (``NPY_DISABLE_CPU_FEATURES``).

These variables are read when numpy is imported and when torch and MKL run their first
kernel, so :func:`pin_environment` must run before either is loaded: ``train`` calls it
first thing.  In a process that has already loaded them it changes nothing (no other code of
that process sees a changed environment) and :func:`in_force` tells what runs.

The core imports neither numpy nor torch at module level (this module is imported first).
"""

import ctypes
import os
import sys

#: The environment of pinned training: torch's AVX2 kernels (every x86-64-v3 CPU has them),
#: MKL's branch that is the same on every vendor, numpy's baseline loops only.
PINNED_ENV = {
    'ATEN_CPU_CAPABILITY': 'avx2',
    'MKL_CBWR': 'COMPATIBLE',
    'NPY_DISABLE_CPU_FEATURES': 'X86_V3 X86_V4 AVX512_ICL AVX512_SPR',
}

#: What :func:`in_force` reports when the pin holds (MKL's branch 3 is COMPATIBLE).
PINNED_STATE = {'torch_cpu_capability': 'AVX2', 'mkl_cbwr_branch': 'COMPATIBLE',
                'numpy_dispatch': []}

#: MKL's branch numbers (mkl_service.h, MKL_CBWR_*) as names.
_MKL_BRANCHES = {0: 'OFF', 1: 'OFF', 2: 'AUTO', 3: 'COMPATIBLE', 4: 'SSE2', 6: 'SSSE3',
                 7: 'SSE4_1', 8: 'SSE4_2', 9: 'AVX', 10: 'AVX2', 11: 'AVX512_MIC',
                 12: 'AVX512', 13: 'AVX512_MIC_E1', 14: 'AVX512_E1'}


def loaded():
    """Return the names of the numeric libraries this process has already imported."""
    return [name for name in ('numpy', 'torch') if name in sys.modules]


def pin_environment(environ=None):
    """
    Set :data:`PINNED_ENV` in ``environ`` (default ``os.environ``) if nothing is loaded yet.

    Returns True when the variables were set before numpy and torch were imported (they
    then take effect), False when one of them was already loaded: the environment is left
    as it is, since the running process would not follow it anyway.
    """
    if loaded():
        return False
    (os.environ if environ is None else environ).update(PINNED_ENV)
    return True


def in_force():
    """
    Return the numerics this process runs with (imports numpy and torch).

    ``torch_cpu_capability``: ATen's kernel set (``AVX2``, ``AVX512``, ``DEFAULT``, ...);
    ``mkl_cbwr_branch``: MKL's reproducibility branch (``OFF``: automatic dispatch, or
    ``unknown`` when torch's MKL does not say); ``numpy_dispatch``: numpy's enabled
    dispatch targets beyond its baseline; ``env``: the pinned variables as set (None:
    unset).  Threads are the training's own setting (``TrainConfig.threads``).
    """
    import numpy as np
    import torch
    umath = np._core._multiarray_umath
    dispatch = [name for name in umath.__cpu_dispatch__
                if umath.__cpu_features__.get(name, False)]
    return {'torch_cpu_capability': torch.backends.cpu.get_cpu_capability(),
            'mkl_cbwr_branch': _mkl_branch(torch), 'numpy_dispatch': dispatch,
            'env': {name: os.environ.get(name) for name in PINNED_ENV}}


def is_pinned(state):
    """Return True when ``state`` (:func:`in_force`) is :data:`PINNED_STATE`."""
    return all(state.get(key) == value for key, value in PINNED_STATE.items())


def describe(state):
    """Return a short text of ``state`` (:func:`in_force`): 'torch AVX2, MKL OFF, numpy X86_V3'."""
    return (f"torch {state['torch_cpu_capability']}, MKL {state['mkl_cbwr_branch']}, numpy "
            f"{' '.join(state['numpy_dispatch']) or 'baseline'}")


def _mkl_branch(torch):
    """Return MKL's current CNR branch by name, or ``unknown``."""
    path = os.path.join(os.path.dirname(torch.__file__), 'lib', 'libtorch_cpu.so')
    try:
        get = ctypes.CDLL(path).mkl_serv_cbwr_get
    except (OSError, AttributeError):
        return 'unknown'
    get.restype = ctypes.c_int
    return _MKL_BRANCHES.get(get(ctypes.c_int(1)), 'unknown')  # 1: MKL_CBWR_BRANCH
