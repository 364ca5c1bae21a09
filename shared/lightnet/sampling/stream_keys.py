"""Stream keys: one 64-bit key per (seed, named stream), the key half of ``sampling.rng``'s
(key, index, dimension). Apart from rng so that deriving keys (a network built to be validated, a
manifest check) does not load numba, which the draws need."""

from __future__ import annotations

import hashlib

import numpy as np


def stream_key(seed: int, name: str) -> np.uint64:
    """A 64-bit key for one named stream (a node, the renderer) under one seed."""
    h = hashlib.blake2b(f"{int(seed)}:{name}".encode(), digest_size=8).digest()
    return np.uint64(int.from_bytes(h, "little"))
