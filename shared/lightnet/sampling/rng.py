"""Counter-based random numbers: a value is a pure function of (key, index, dimension).

A key is derived from (seed, node name); the index is a pixel-sample, photon or record id; the
dimension numbers the draws along one path. No state is carried, so results never depend on how
requests were bundled, which thread ran them, or which machine. The arithmetic is written once,
as the scalar kernels of ``sampling.jit``; these functions run them over arrays for numpy code.
Keys come from ``sampling.stream_keys``.
"""

from __future__ import annotations

import numpy as np

from .jit import jit, stream_base, uniform_at
from .jit import mix64 as mix64_scalar


@jit
def _mix64_each(x, out):
    for i in range(x.shape[0]):
        out[i] = mix64_scalar(x[i])


@jit
def _uniforms(key, index, first_dim, out):
    for i in range(index.shape[0]):
        base = stream_base(key, index[i])
        for j in range(out.shape[1]):
            out[i, j] = uniform_at(base, first_dim + j)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer, a bijective avalanche mix, on every uint64 of x."""
    x = np.ascontiguousarray(x, dtype=np.uint64)
    out = np.empty_like(x)
    _mix64_each(x.reshape(-1), out.reshape(-1))
    return out


def uniforms(key: np.uint64, index: np.ndarray, first_dim: int, count: int) -> np.ndarray:
    """Uniform floats in [0, 1), shape index.shape + (count,), at dimensions first_dim .. first_dim + count - 1."""
    idx = np.ascontiguousarray(index, dtype=np.uint64)
    out = np.empty(idx.shape + (count,))
    _uniforms(np.uint64(key), idx.reshape(-1), int(first_dim), out.reshape(-1, count))
    return out


def uniform(key: np.uint64, index: np.ndarray, dim: int) -> np.ndarray:
    """Uniform floats in [0, 1) for each index at one dimension."""
    return uniforms(key, index, dim, 1)[..., 0]
