"""Hit records as a struct of arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Hits:
    """Closest hits of n rays; entries where ``hit`` is False are undefined except shape == -1."""

    hit: np.ndarray        # (n,) bool
    t: np.ndarray          # (n,) float64, inf on a miss
    position: np.ndarray   # (n,3)
    ng: np.ndarray         # (n,3) unit geometric normal (the shape's front side)
    shape: np.ndarray      # (n,) int32 shape index, -1 on a miss
    prim: np.ndarray       # (n,) int32 triangle index within the scene, -1 for spheres and misses
    material: np.ndarray   # (n,) int32 material index, -1 on a miss

    def __len__(self) -> int:
        return len(self.t)
