"""Batched closest-hit and any-hit queries.

Triangles go to one Embree scene (embreex releases the GIL, so threads scale); spheres are
intersected analytically, since a tessellated glass sphere would distort caustics. Merging the two
runs in a jitted kernel (hit_kernels) to keep numpy glue out of the ray loop.
"""

from __future__ import annotations

import numpy as np
from embreex import mesh_construction, rtcore_scene

from .hit_kernels import any_sphere_before, finish_hits
from .hits import Hits


class RayTracer:
    """Closest-hit (`intersect`) and shadow (`occluded`) queries over arrays of rays."""

    def __init__(self, triangles: np.ndarray, tri_shape: np.ndarray, tri_normal: np.ndarray,
                 sphere_center: np.ndarray, sphere_radius: np.ndarray, sphere_shape: np.ndarray,
                 shape_material: np.ndarray):
        self.tri_shape = np.ascontiguousarray(tri_shape, dtype=np.int32)
        self.tri_normal = np.ascontiguousarray(tri_normal, dtype=np.float64)
        self.tri_p0 = np.ascontiguousarray(np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)[:, 0])
        self.sphere_center = np.ascontiguousarray(sphere_center, dtype=np.float64).reshape(-1, 3)
        self.sphere_radius = np.ascontiguousarray(sphere_radius, dtype=np.float64).reshape(-1)
        self.sphere_shape = np.ascontiguousarray(sphere_shape, dtype=np.int32).reshape(-1)
        self.shape_material = np.ascontiguousarray(shape_material, dtype=np.int32)
        self._embree = None
        if len(triangles):
            self._embree = rtcore_scene.EmbreeScene()
            mesh_construction.TriangleMesh(self._embree, np.ascontiguousarray(triangles, dtype=np.float32))
        self.rays_traced = 0  # a statistic only; races between threads may drop counts

    def intersect(self, origin: np.ndarray, direction: np.ndarray, tmax: np.ndarray | None = None) -> Hits:
        n = len(origin)
        self.rays_traced += n
        origin = np.ascontiguousarray(origin, dtype=np.float64)
        direction = np.ascontiguousarray(direction, dtype=np.float64)
        tm = np.full(n, np.inf) if tmax is None else np.ascontiguousarray(tmax, dtype=np.float64)
        if self._embree is not None and n:
            # Only primitive ids come back (30 % faster than Embree's full hit record); the distance
            # is recomputed exactly against the hit triangle's plane in finish_hits.
            kw = {} if tmax is None else {"dists": tm.astype(np.float32)}
            prim_in = self._embree.run(origin.astype(np.float32), direction.astype(np.float32), **kw)
        else:
            prim_in = np.full(n, -1, dtype=np.int32)
        hit = np.empty(n, dtype=np.bool_)
        t = np.empty(n)
        position, ng = np.empty((n, 3)), np.empty((n, 3))
        shape, prim, material = np.empty(n, np.int32), np.empty(n, np.int32), np.empty(n, np.int32)
        finish_hits(origin, direction, prim_in, tm, self.tri_p0, self.tri_shape, self.tri_normal, self.sphere_center,
                    self.sphere_radius, self.sphere_shape, self.shape_material,
                    hit, t, position, ng, shape, prim, material)
        return Hits(hit, t, position, ng, shape, prim, material)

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
        if len(self.sphere_radius) and n:
            any_sphere_before(np.ascontiguousarray(origin, dtype=np.float64),
                              np.ascontiguousarray(direction, dtype=np.float64),
                              np.ascontiguousarray(tmax, dtype=np.float64), self.sphere_center,
                              self.sphere_radius, occ)
        return occ
