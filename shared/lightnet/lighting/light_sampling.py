"""Next-event estimation: irradiance from emitters by shadow rays, shared by `direct` and `pathtrace`."""

from __future__ import annotations

import numpy as np

from ..sampling.warp import dot
from ..sampling.rng import uniforms
from ..sampling.warp import cosine_hemisphere, to_world
from ..scene.environment import ENV_STREAM_SALT
from ..scene.lights import DIRECTIONAL, SPOT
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
    if getattr(scene, "environment", None) is not None:
        add_environment(scene, p, n, key, index, samples, e, ns)
    return e


def add_environment(scene, p: np.ndarray, n: np.ndarray, key: np.uint64, index: np.ndarray, samples: int,
                    out: np.ndarray, ns: np.ndarray | None = None) -> None:
    """out += irradiance from the environment: ``samples`` cosine-weighted shadow rays about n per
    point, each escaping ray adding L(w) pi (with shading normals: times cos_s / cos_g, clamped at 0).
    Its own stream (key ^ ENV_STREAM_SALT, the point's index, dimensions 0 .. 2*samples - 1)."""
    env = scene.environment
    m = len(p)
    sampled = hasattr(env, "sample")   # an envmap: also drawn by its own density, weighted by MIS
    width = 6 if sampled else 2
    u = uniforms(np.uint64(key) ^ ENV_STREAM_SALT, index, 0, width * samples).reshape(m * samples, width)
    pk, nk = np.repeat(p, samples, axis=0), np.repeat(n, samples, axis=0)
    nsk = None if ns is None else np.repeat(ns, samples, axis=0)
    w = to_world(cosine_hemisphere(u[:, 0], u[:, 1]), nk)
    # The cosine-weighted sample: L pi (times cos_s / cos_g with shading normals), its MIS weight.
    weight = np.pi * _env_visible(scene, pk, nk, w, nsk)
    if sampled:
        with np.errstate(invalid="ignore", divide="ignore"):
            p_cos = np.maximum(dot(nk, w), 0.0) / np.pi
            weight *= _power(p_cos, env.pdf(w))
        wl, p_env = env.sample(u[:, 2:6])
        cos_g = dot(nk, wl)
        f = np.where(cos_g > 0, _env_visible(scene, pk, nk, wl, nsk), 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            gl = np.where((cos_g > 0) & (p_env > 0), f * cos_g / p_env * _power(p_env, cos_g / np.pi), 0.0)
        out += (env.eval(wl) * (gl / samples)[:, None]).reshape(m, samples, 3).sum(axis=1)
    out += (env.eval(w) * (weight / samples)[:, None]).reshape(m, samples, 3).sum(axis=1)


def _power(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The power heuristic's weight a^2 / (a^2 + b^2) (0 where both are 0)."""
    a2, b2 = a * a, b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(a2 + b2 > 0, a2 / (a2 + b2), 0.0)


def _env_visible(scene, p: np.ndarray, n: np.ndarray, w: np.ndarray, ns: np.ndarray | None) -> np.ndarray:
    """1 where the ray from p along w (above the geometric surface) escapes the scene, else 0;
    with shading normals times cos_s / cos_g (clamped at 0)."""
    o = scene.offset(p, n, w)
    far = 2.0 * scene.extent + np.abs(o).max(initial=0.0) * 2.0   # beyond every surface
    f = (~scene.tracer.occluded(o, np.ascontiguousarray(w), np.full(len(o), far))).astype(np.float64)
    if ns is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            f *= np.maximum(dot(ns, w), 0.0) / np.maximum(dot(n, w), 1e-12)
    return f


def add_point_lights(scene, p: np.ndarray, n: np.ndarray, weight: np.ndarray, rows: np.ndarray,
                     out: np.ndarray, ns: np.ndarray | None = None) -> None:
    """out[rows] += weight * E from the point lights (exact, one shadow ray per light and point);
    ``ns`` as in ``direct_irradiance``."""
    pl = scene.point_lights
    for j in range(pl.count):  # loops over lights, never over points
        if pl.kind[j] == DIRECTIONAL:
            _add_directional(scene, j, p, n, weight, rows, out, ns)
            continue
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
        if pl.kind[j] == SPOT:
            vis = vis * pl.falloff(j, -w[idx])
        out[rows[idx]] += weight[idx] * pl.intensity[j] * (cos_s[idx] * vis / dist2[idx])[:, None]


def _add_directional(scene, j: int, p: np.ndarray, n: np.ndarray, weight: np.ndarray, rows: np.ndarray,
                     out: np.ndarray, ns: np.ndarray | None) -> None:
    """out[rows] += weight * E cos for directional light j: one shadow ray toward it, out of the scene."""
    pl = scene.point_lights
    w = np.broadcast_to(-pl.direction[j], p.shape)
    cos_s = dot(n, w) if ns is None else dot(ns, w)
    front = (cos_s > 0) if ns is None else (cos_s > 0) & (dot(n, w) > 0)
    idx = np.nonzero(front)[0]
    if not len(idx):
        return
    o = scene.offset(p[idx], n[idx], w[idx])
    # Far enough to leave the bounding sphere from any point inside it.
    tmax = np.full(len(idx), 2.0 * pl.radius + np.linalg.norm(o - pl.center, axis=1).max())
    vis = ~scene.tracer.occluded(o, np.ascontiguousarray(w[idx]), tmax)
    out[rows[idx]] += weight[idx] * pl.intensity[j] * (cos_s[idx] * vis)[:, None]

