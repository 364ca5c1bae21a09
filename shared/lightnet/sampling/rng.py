"""Counter-based random numbers: a value is a pure function of (key, index, dimension).

A key is derived from (seed, node name); the index is a pixel-sample, photon or record id; the
dimension numbers the draws along one path. No state is carried, so results never depend on how
requests were bundled, which thread ran them, or which machine.
"""

from __future__ import annotations

import hashlib

import numpy as np

_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer: a bijective avalanche mix of uint64 values."""
    x = x ^ (x >> _S30)
    x = x * _C1
    x = x ^ (x >> _S27)
    x = x * _C2
    return x ^ (x >> _S31)


def stream_key(seed: int, name: str) -> np.uint64:
    """A 64-bit key for one named stream (a node, the renderer) under one seed."""
    h = hashlib.blake2b(f"{int(seed)}:{name}".encode(), digest_size=8).digest()
    return np.uint64(int.from_bytes(h, "little"))


def uniform(key: np.uint64, index: np.ndarray, dim: int | np.ndarray) -> np.ndarray:
    """Uniform floats in [0, 1) for each index at the given dimension(s) (broadcast)."""
    with np.errstate(over="ignore"):
        idx = np.asarray(index, dtype=np.uint64)
        d = np.asarray(dim, dtype=np.uint64)
        h = mix64(mix64(idx ^ key) + (d + np.uint64(1)) * _GOLDEN)
    return (h >> _S11).astype(np.float64) * (1.0 / 9007199254740992.0)


def uniforms(key: np.uint64, index: np.ndarray, first_dim: int, count: int) -> np.ndarray:
    """(n, count) uniforms at dimensions first_dim .. first_dim + count - 1."""
    dims = np.arange(first_dim, first_dim + count, dtype=np.uint64)
    return uniform(key, np.asarray(index, dtype=np.uint64)[:, None], dims[None, :])
