"""Photon emission and tracing (Jensen 1996), vectorized over batches of photons.

Every random number a photon uses is ``uniform(key, photon_index, dim)``: the photon's global
index (0 .. N-1 over the whole map) and a dimension fixed by what the number decides. A photon's
path is therefore a pure function of (seed, node name, index), whichever chunk, thread or machine
traces it.
"""

from __future__ import annotations

import numpy as np

from ...sampling.rng import uniforms
from ...sampling.warp import cosine_hemisphere, to_world, uniform_sphere
from ...scene.materials import DIFFUSE
from .kernels import photon_bounce
from .projection import aim

# Dimensions of a photon's random stream: emission first, then a fixed block per bounce.
DIM_SELECT, DIM_POS1, DIM_POS2, DIM_DIR1, DIM_DIR2 = 0, 1, 2, 3, 4
DIM_BOUNCE0, DIMS_PER_BOUNCE = 5, 3   # per bounce: direction u1 (or Fresnel), direction u2, roulette

CAUSTIC, GLOBAL = "caustic", "global"


def emit(scene, key: np.uint64, index: np.ndarray, total: int,
         toward: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origins, directions and RGB powers of photons ``index`` out of ``total``.

    Each photon picks its light by a power CDF with its own random number and carries
    flux / (total * selection probability), so the map's power sums to the lights' flux in
    expectation and the photon count per light follows power without any fixed split.
    Area lights: position by area, direction cosine-weighted about the emitter normal.
    Point lights: direction uniform over the sphere. With ``toward`` (bounding spheres, see
    projection.py) directions are aimed at those spheres instead, power x p/q.
    """
    m = len(index)
    o = np.zeros((m, 3))
    d = np.zeros((m, 3))
    power = np.zeros((m, 3))
    area_lights, point_lights = scene.area_lights, scene.point_lights
    p_area = area_lights.total_power if area_lights.count else 0.0
    p_point = point_lights.total_power if point_lights.count else 0.0
    p_all = p_area + p_point
    if m == 0 or p_all <= 0:
        return o, d, power
    u = uniforms(key, index, 0, DIM_BOUNCE0)   # column k is dimension k
    frac_area = p_area / p_all
    is_area = u[:, DIM_SELECT] < frac_area
    if is_area.any():
        i = np.nonzero(is_area)[0]
        # Rescaling the selector keeps one random number for the whole light choice.
        u_sel = np.minimum(u[i, DIM_SELECT] / frac_area, np.nextafter(1.0, 0.0))
        pos, nrm, rad, pdf_area = area_lights.sample(u_sel, u[i, DIM_POS1], u[i, DIM_POS2])
        u1, u2 = u[i, DIM_DIR1], u[i, DIM_DIR2]
        di = to_world(cosine_hemisphere(u1, u2), nrm)
        f = 1.0
        if toward is not None:
            da, f, aimed = aim(pos, nrm, u1, u2, toward)
            di[aimed] = da[aimed]
        o[i] = scene.offset(pos, nrm, di)
        d[i] = di
        # flux of the sampled point and direction: L cos / (pdf_area * cos/pi) = pi L / pdf_area
        power[i] = rad * (f * np.pi / (pdf_area * frac_area * total))[:, None]
    if (~is_area).any():
        i = np.nonzero(~is_area)[0]
        w = point_lights.intensity.mean(axis=1)
        pmf = w / w.sum()
        cdf = np.cumsum(pmf)
        cdf[-1] = 1.0
        u_sel = (u[i, DIM_SELECT] - frac_area) / (1.0 - frac_area)
        k = np.minimum(np.searchsorted(cdf, u_sel, side="right"), point_lights.count - 1)
        u1, u2 = u[i, DIM_DIR1], u[i, DIM_DIR2]
        di = uniform_sphere(u1, u2)
        f = 1.0
        if toward is not None:
            da, f, aimed = aim(point_lights.position[k], None, u1, u2, toward)
            di[aimed] = da[aimed]
        d[i] = di
        o[i] = point_lights.position[k]
        power[i] = point_lights.intensity[k] * (f * 4 * np.pi / ((1.0 - frac_area) * pmf[k] * total))[:, None]
    return o, d, power


def trace_photons(scene, key: np.uint64, first: int, count: int, total: int, kind: str,
                  exclude_direct: bool = False, max_bounces: int = 64,
                  with_normal: bool = False, toward=None) -> dict[str, np.ndarray]:
    """Shoot photons ``first .. first+count-1`` of a ``total``-photon map and return those stored.

    kind ``caustic`` stores at the first diffuse hit of paths with at least one specular bounce
    before it (L S+ D) and ends the photon there. kind ``global`` stores at every diffuse hit
    (``exclude_direct``: not at a path's first diffuse hit, which direct light and a caustic map
    cover) and continues by Russian roulette on the albedo. Mirrors and glass scatter as
    ``bsdf_kernels.specular_direction`` (glass: reflect or refract by Fresnel roulette). Each
    bounce's work after ``intersect`` is the jitted ``kernels.photon_bounce``; a numpy
    version of the same rules (tests/helpers/oracles.py) gives bit-identical maps on the test scenes.

    Returns ``position`` (m,3) float32, ``direction`` (m,3) float32 (the photon's travel direction,
    pointing into the surface) and ``power`` (m,3) float32, ordered by (photon index, bounce), so
    chunks concatenated in index order give the same map however the range was split. With
    ``with_normal`` also ``normal`` (m,3) float32: the surface's geometric normal on the side the
    photon arrived from (for precomputed irradiance). ``toward``: bounding spheres to aim the
    photons at (a caustic map's projection, projection.py); None shoots as the lights emit.
    """
    mats = scene.materials
    kind_tab = np.ascontiguousarray(mats.kind)
    albedo_tab = np.ascontiguousarray(mats.albedo, dtype=np.float64)
    ior_tab = np.ascontiguousarray(mats.ior, dtype=np.float64)
    twosided_tab = np.ascontiguousarray(mats.twosided)
    idx = np.arange(first, first + count, dtype=np.uint64)
    o, d, power = emit(scene, key, idx, total, toward)
    live = np.nonzero(power.max(axis=1) > 0)[0]
    idx, o, d, power = idx[live], o[live], d[live], power[live]
    specular = np.zeros(len(idx), dtype=np.bool_)
    n_diffuse = np.zeros(len(idx), dtype=np.int32)
    parts = []   # per bounce: (idx, bounce, position, direction, power, normal), rows in index order
    for bounce in range(max_bounces):
        n = len(idx)
        if not n:
            break
        h = scene.tracer.intersect(o, d)
        s_idx = np.empty(n, dtype=np.uint64)
        s_pos, s_dir, s_pow, s_nrm = (np.empty((n, 3)) for _ in range(4))
        new_o, new_d = np.empty((n, 3)), np.empty((n, 3))
        stored, alive = photon_bounce(h.hit, h.position, h.ng, h.material, d, idx, power, specular, n_diffuse,
                                      kind_tab, albedo_tab, ior_tab, twosided_tab, np.uint64(key),
                                      DIM_BOUNCE0 + DIMS_PER_BOUNCE * bounce, kind == CAUSTIC, bool(exclude_direct),
                                      bounce == max_bounces - 1, float(scene.eps),
                                      s_idx, s_pos, s_dir, s_pow, s_nrm, new_o, new_d)
        if stored:
            parts.append((s_idx[:stored], np.full(stored, bounce, dtype=np.int32), s_pos[:stored], s_dir[:stored],
                          s_pow[:stored], s_nrm[:stored]))
        # The kernel compacted the survivors into the first ``alive`` rows.
        idx, power, specular, n_diffuse = idx[:alive], power[:alive], specular[:alive], n_diffuse[:alive]
        o, d = new_o[:alive], new_d[:alive]
    if not parts:
        return empty_result(with_normal)
    photon, bounce_of = np.concatenate([q[0] for q in parts]), np.concatenate([q[1] for q in parts])
    order = np.lexsort((bounce_of, photon))
    return {name: np.concatenate([q[2 + j] for q in parts])[order].astype(np.float32)
            for j, name in enumerate(result_keys(with_normal))}


def result_keys(with_normal: bool) -> tuple[str, ...]:
    """The (m,3) float32 arrays a chunk returns."""
    return ("position", "direction", "power") + (("normal",) if with_normal else ())


def empty_result(with_normal: bool = False) -> dict[str, np.ndarray]:
    """What a chunk that stores no photon returns."""
    return {k: np.zeros((0, 3), dtype=np.float32) for k in result_keys(with_normal)}


def can_store(scene, kind: str) -> bool:
    """False when no photon of a ``kind`` map can be stored in ``scene``, however it is traced: a
    caustic map needs a specular bounce (L S+ D), so a scene without mirror or glass materials gives
    an empty one. (Materials no shape uses count too: the test is conservative.)"""
    if kind == CAUSTIC:
        return bool(np.any(scene.materials.kind != DIFFUSE))
    return True
