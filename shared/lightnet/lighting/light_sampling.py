"""Next-event estimation: irradiance from emitters by shadow rays, shared by `direct` and `pathtrace`."""

from __future__ import annotations

import numpy as np

from ..sampling.warp import dot
from .facade import REQUEST_BYTES
from .nee_kernels import accumulate_visible, nee_rays, nee_rays_shaded

SHADOW_RAY_BYTES = 128   # per shadow ray: float32 origin, direction and tmax, its contribution, uniforms


def shadow_ray_memory(param: str, per: str, params: dict, rows: int,
                      threads: int) -> list[tuple[str, float, str]]:
    """The memory estimate of an op whose every row casts ``params[param]`` shadow rays (``direct``
    per request, ``pathtrace`` per vertex): each thread's bundle, its rows' temporaries and rays."""
    return [(param, rows * threads * (REQUEST_BYTES + SHADOW_RAY_BYTES * params[param]),
             f"{params[param]} shadow rays per {per}")]


def direct_irradiance(scene, p: np.ndarray, n: np.ndarray, key: np.uint64, index: np.ndarray,
                      samples: int, ns: np.ndarray | None = None) -> np.ndarray:
    """Shadowed irradiance E (len(p), 3) at points p with normals n from all emitters.

    Area lights: ``samples`` shadow rays per point, emitter chosen by power and point by area
    (area sampling; the pdf becomes solid angle through dist^2 / cos_light). Point lights: one
    exact shadow ray each, I cos / r^2. Random dimensions used: 0 .. 3*samples - 1. ``ns``: shading
    normals (scene/normals.py), where given: cosines are theirs, and light from behind the
    geometric surface n adds nothing.
    """
    m = len(p)
    e = np.zeros((m, 3))
    if m == 0:
        return e
    weight, rows = np.ones((m, 3)), np.arange(m)
    al = scene.area_lights
    if al.count:
        k = m * samples
        o, d = np.empty((k, 3), np.float32), np.empty((k, 3), np.float32)  # Embree's precision
        tmax, c = np.empty(k, np.float32), np.empty((k, 3))
        cdf, pmf, area, n_tri, p0, e1, e2, tn, sc, sr = al.kernel_args()
        if ns is None:
            nee_rays(np.ascontiguousarray(p), np.ascontiguousarray(n), np.uint64(key),
                     np.ascontiguousarray(index, dtype=np.uint64), samples, cdf, pmf, area, al.radiance,
                     n_tri, p0, e1, e2, tn, sc, sr, scene.eps, o, d, tmax, c)
        else:
            nee_rays_shaded(np.ascontiguousarray(p), np.ascontiguousarray(n), np.ascontiguousarray(ns, dtype=np.float64),
                            np.uint64(key), np.ascontiguousarray(index, dtype=np.uint64), samples, cdf, pmf, area,
                            al.radiance, n_tri, p0, e1, e2, tn, sc, sr, scene.eps, o, d, tmax, c)
        visible = ~scene.tracer.occluded(o, d, tmax)
        accumulate_visible(c, visible, samples, rows, e)
    add_point_lights(scene, p, n, weight, rows, e, ns)
    return e


def add_point_lights(scene, p: np.ndarray, n: np.ndarray, weight: np.ndarray, rows: np.ndarray,
                     out: np.ndarray, ns: np.ndarray | None = None) -> None:
    """out[rows] += weight * E from the point lights (exact, one shadow ray per light and point);
    ``ns`` as in ``direct_irradiance``."""
    pl = scene.point_lights
    for j in range(pl.count):  # loops over lights, never over points
        v = pl.position[j] - p
        dist2 = dot(v, v)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = v / np.sqrt(dist2)[:, None]
        cos_s = dot(n, w) if ns is None else dot(ns, w)
        front = (cos_s > 0) if ns is None else (cos_s > 0) & (dot(n, w) > 0)   # none through the surface
        idx = np.nonzero(front & (dist2 > 0))[0]  # a light exactly at the point adds nothing
        if not len(idx):
            continue
        o = scene.offset(p[idx], n[idx], w[idx])
        tmax = np.linalg.norm(pl.position[j] - o, axis=1) * (1 - 1e-4)
        vis = ~scene.tracer.occluded(o, w[idx], tmax)
        out[rows[idx]] += weight[idx] * pl.intensity[j] * (cos_s[idx] * vis / dist2[idx])[:, None]

