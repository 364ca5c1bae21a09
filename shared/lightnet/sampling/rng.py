"""Counter-based random numbers: a value is a pure function of (key, index, dimension).

A key is derived from (seed, node name); the index is a pixel-sample, photon or record id; the
dimension numbers the draws along one path. No state is carried, so results never depend on how
requests were bundled, which thread ran them, or which machine. The arithmetic is written once,
as the scalar kernels of ``sampling.jit``; these functions run them over arrays for numpy code.
"""

from __future__ import annotations

import functools
import hashlib

import numpy as np


def stream_key(seed: int, name: str) -> np.uint64:
    """A 64-bit key for one named stream (a node, the renderer) under one seed."""
    h = hashlib.blake2b(f"{int(seed)}:{name}".encode(), digest_size=8).digest()
    return np.uint64(int.from_bytes(h, "little"))


# The array loops name the scalar kernels through ``_scalar``, the module ``sampling.jit``, bound
# by ``_loops`` on first use: numba (0.2 s) then loads only when numbers are drawn, not for
# stream_key alone (manifest checks, a network built to be validated).
def _mix64_each(x, out):
    for i in range(x.shape[0]):
        out[i] = _scalar.mix64(x[i])


def _uniforms(key, index, first_dim, out):
    for i in range(index.shape[0]):
        base = _scalar.stream_base(key, index[i])
        for j in range(out.shape[1]):
            out[i, j] = _scalar.uniform_at(base, first_dim + j)


@functools.cache
def _loops():
    global _scalar
    from . import jit as _scalar
    return _scalar.jit(_mix64_each), _scalar.jit(_uniforms)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer, a bijective avalanche mix, on every uint64 of x."""
    x = np.ascontiguousarray(x, dtype=np.uint64)
    out = np.empty_like(x)
    _loops()[0](x.reshape(-1), out.reshape(-1))
    return out


def uniforms(key: np.uint64, index: np.ndarray, first_dim: int, count: int) -> np.ndarray:
    """Uniform floats in [0, 1), shape index.shape + (count,), at dimensions first_dim .. first_dim + count - 1."""
    idx = np.ascontiguousarray(index, dtype=np.uint64)
    out = np.empty(idx.shape + (count,))
    _loops()[1](np.uint64(key), idx.reshape(-1), int(first_dim), out.reshape(-1, count))
    return out


def uniform(key: np.uint64, index: np.ndarray, dim: int) -> np.ndarray:
    """Uniform floats in [0, 1) for each index at one dimension."""
    return uniforms(key, index, dim, 1)[..., 0]
