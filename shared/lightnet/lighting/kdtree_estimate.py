"""A stored photon map and its density estimate: k nearest photons by scipy's cKDTree."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

FILTERS = ("box", "cone", "epanechnikov")
_QUERY_BATCH = 8192  # bounds the (batch, k) neighbour arrays to a few tens of MB


class PhotonMap:
    """Photons (position, travel direction, RGB power) and a kd-tree over their positions."""

    def __init__(self, position: np.ndarray, direction: np.ndarray, power: np.ndarray):
        self.position = np.ascontiguousarray(position, dtype=np.float32).reshape(-1, 3)
        self.direction = np.ascontiguousarray(direction, dtype=np.float32).reshape(-1, 3)
        self.power = np.ascontiguousarray(power, dtype=np.float32).reshape(-1, 3)
        # balanced_tree=False builds by sliding midpoint: much faster than median splits and
        # deterministic for the same input order.
        self.tree = cKDTree(self.position.astype(np.float64), balanced_tree=False) if len(self) else None

    def __len__(self) -> int:
        return len(self.position)

    def nbytes(self) -> int:
        """Bytes of the photon arrays plus the tree's own copies of points and indices (nodes not counted)."""
        n = self.position.nbytes + self.direction.nbytes + self.power.nbytes
        if self.tree is not None:
            n += self.tree.data.nbytes + self.tree.indices.nbytes
        return n

    def flux_density(self, p: np.ndarray, n: np.ndarray, k: int, max_radius: float,
                     filter: str = "cone", cone_k: float = 1.1) -> np.ndarray:
        """Filtered incident flux per unit area, (len(p), 3): sum of w_i * power_i / (pi r^2).

        r is the distance of the k-th nearest photon, or ``max_radius`` when fewer than k lie
        within it (a fixed-radius estimate where photons are sparse, as in Jensen's code).
        Only photons whose travel direction points into the side ``n`` faces count, so light on
        the far side of a thin wall does not leak through. Kernels are normalized to integrate
        to pi r^2 over the disc: box w = 1; cone w = (1 - d / (cone_k r)) / (1 - 2 / (3 cone_k));
        Epanechnikov w = 2 (1 - d^2 / r^2).
        """
        m = len(p)
        out = np.zeros((m, 3))
        if self.tree is None or m == 0:
            return out
        k = int(min(k, len(self)))
        for a in range(0, m, _QUERY_BATCH):
            b = min(m, a + _QUERY_BATCH)
            dist, ind = self.tree.query(p[a:b], k=k, distance_upper_bound=max_radius, workers=1)
            dist = dist.reshape(b - a, k)
            ind = ind.reshape(b - a, k)
            found = np.isfinite(dist)
            full = found[:, -1]
            # Coincident photons could make r zero; the floor keeps the estimate finite.
            r = np.maximum(np.where(full, dist[:, -1], max_radius), 1e-12)
            safe = np.where(found, ind, 0)
            facing = np.einsum("ijk,ik->ij", self.direction[safe], n[a:b]) < 0
            use = found & facing
            d = np.where(found, dist, 0.0)
            rr = r[:, None]
            if filter == "box":
                w = use.astype(np.float64)
            elif filter == "cone":
                w = use * (1.0 - d / (cone_k * rr)) / (1.0 - 2.0 / (3.0 * cone_k))
            elif filter == "epanechnikov":
                w = use * 2.0 * (1.0 - (d / rr) ** 2)
            else:
                raise ValueError(f"unknown filter {filter!r} (known: {', '.join(FILTERS)})")
            flux = np.einsum("ij,ijc->ic", w, self.power[safe].astype(np.float64))
            out[a:b] = flux / (np.pi * r * r)[:, None]
        return out
