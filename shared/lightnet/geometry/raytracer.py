"""Batched closest-hit and any-hit queries.

Triangles go to one Embree scene (embreex releases the GIL, so threads scale); spheres are
intersected analytically in numpy, since a tessellated glass sphere would distort caustics.
"""

from __future__ import annotations

import numpy as np
from embreex import mesh_construction, rtcore_scene

from .hits import Hits


class RayTracer:
    """Closest-hit (`intersect`) and shadow (`occluded`) queries over arrays of rays."""

    def __init__(self, triangles: np.ndarray, tri_shape: np.ndarray, tri_normal: np.ndarray,
                 sphere_center: np.ndarray, sphere_radius: np.ndarray, sphere_shape: np.ndarray,
                 shape_material: np.ndarray):
        self.tri_shape = tri_shape.astype(np.int32)
        self.tri_normal = tri_normal
        self.sphere_center = sphere_center.reshape(-1, 3)
        self.sphere_radius = sphere_radius.reshape(-1)
        self.sphere_shape = sphere_shape.astype(np.int32).reshape(-1)
        self.shape_material = shape_material.astype(np.int32)
        self._embree = None
        if len(triangles):
            self._embree = rtcore_scene.EmbreeScene()
            mesh_construction.TriangleMesh(self._embree, np.ascontiguousarray(triangles, dtype=np.float32))
        self.rays_traced = 0  # a statistic only; races between threads may drop counts

    def intersect(self, origin: np.ndarray, direction: np.ndarray, tmax: np.ndarray | None = None) -> Hits:
        n = len(origin)
        self.rays_traced += n
        t = np.full(n, np.inf)
        prim = np.full(n, -1, dtype=np.int32)
        shape = np.full(n, -1, dtype=np.int32)
        if self._embree is not None and n:
            o32 = np.ascontiguousarray(origin, dtype=np.float32)
            d32 = np.ascontiguousarray(direction, dtype=np.float32)
            kw = {} if tmax is None else {"dists": np.ascontiguousarray(tmax, dtype=np.float32)}
            r = self._embree.run(o32, d32, output=1, **kw)
            p = r["primID"]
            m = (r["geomID"] >= 0) & (p >= 0)
            t[m] = r["tfar"][m]
            prim[m] = p[m]
            shape[m] = self.tri_shape[p[m]]
        sph_t, sph_k = self._spheres(origin, direction)
        closer = sph_t < t
        if tmax is not None:
            closer &= sph_t < tmax
        t[closer] = sph_t[closer]
        prim[closer] = -1
        shape[closer] = self.sphere_shape[sph_k[closer]]
        hit = shape >= 0
        position = origin + direction * np.where(hit, t, 0.0)[:, None]
        ng = np.zeros((n, 3))
        tri = prim >= 0
        ng[tri] = self.tri_normal[prim[tri]]
        sp = hit & ~tri
        if sp.any():
            k = sph_k[sp]
            ng[sp] = (position[sp] - self.sphere_center[k]) / self.sphere_radius[k][:, None]
        material = np.where(hit, self.shape_material[np.maximum(shape, 0)], -1).astype(np.int32)
        return Hits(hit, t, position, ng, ng, shape, prim, material)

    def occluded(self, origin: np.ndarray, direction: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        """True where something lies between origin and origin + tmax * direction."""
        n = len(origin)
        self.rays_traced += n
        occ = np.zeros(n, dtype=bool)
        if self._embree is not None and n:
            r = self._embree.run(np.ascontiguousarray(origin, dtype=np.float32),
                                 np.ascontiguousarray(direction, dtype=np.float32),
                                 dists=np.ascontiguousarray(tmax, dtype=np.float32), query="OCCLUDED")
            occ = r >= 0
        if len(self.sphere_radius):
            sph_t, _ = self._spheres(origin, direction)
            occ |= sph_t < tmax
        return occ

    def _spheres(self, o: np.ndarray, d: np.ndarray, tmin: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
        """Nearest analytic sphere hit per ray (inf where none) and the sphere's index."""
        n = len(o)
        best = np.full(n, np.inf)
        which = np.zeros(n, dtype=np.int64)
        for k in range(len(self.sphere_radius)):  # loops over spheres, never over rays
            oc = o - self.sphere_center[k]
            b = np.einsum("ij,ij->i", oc, d)
            dd = np.einsum("ij,ij->i", d, d)
            c = np.einsum("ij,ij->i", oc, oc) - self.sphere_radius[k] ** 2
            disc = b * b - dd * c
            ok = disc >= 0
            sq = np.sqrt(np.where(ok, disc, 0.0))
            t0 = (-b - sq) / dd
            t1 = (-b + sq) / dd
            t = np.where(t0 > tmin, t0, np.where(t1 > tmin, t1, np.inf))
            t = np.where(ok, t, np.inf)
            better = t < best
            best[better] = t[better]
            which[better] = k
        return best, which
