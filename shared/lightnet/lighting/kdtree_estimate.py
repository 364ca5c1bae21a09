"""A stored photon map and its density estimate: k nearest photons by scipy's cKDTree."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

FILTERS = ("box", "cone", "epanechnikov")
_QUERY_BATCH = 8192  # bounds the (batch, k) neighbour arrays to a few tens of MB


class PhotonMap:
    """Photons (position, travel direction, RGB power) and a kd-tree over their positions."""

    def __init__(self, position: np.ndarray, direction: np.ndarray, power: np.ndarray):
        position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        # Direction and power side by side: a lookup gathers each neighbour's 6 floats in one go.
        self._dir_pow = np.hstack([np.asarray(direction, dtype=np.float32).reshape(-1, 3),
                                   np.asarray(power, dtype=np.float32).reshape(-1, 3)])
        self.direction = self._dir_pow[:, :3]
        self.power = self._dir_pow[:, 3:]
        # balanced_tree=False builds by sliding midpoint: much faster than median splits and
        # deterministic for the same input order.
        self.tree = cKDTree(position, balanced_tree=False) if len(position) else None
        # The tree keeps the float64 points; holding them once saves 12 bytes a photon.
        self.position = self.tree.data if self.tree is not None else position

    def __len__(self) -> int:
        return len(self.position)

    def nbytes(self) -> int:
        """Bytes held per map: points (in the tree), directions, powers, the tree's index array and
        its nodes (scipy's ckdtreenode is 9 machine words)."""
        n = self.position.nbytes + self._dir_pow.nbytes
        if self.tree is not None:
            n += self.tree.indices.nbytes + 72 * self.tree.size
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
            g = self._dir_pow[safe]
            facing = np.einsum("ijk,ik->ij", g[..., :3], n[a:b].astype(np.float32)) < 0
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
            flux = (w[:, None, :] @ g[..., 3:].astype(np.float64))[:, 0]
            out[a:b] = flux / (np.pi * r * r)[:, None]
        return out
