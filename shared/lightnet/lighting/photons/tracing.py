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
from ...scene.lights import DIRECTIONAL, SPOT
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
    env = getattr(scene, "environment", None)
    # The sky's flux into the bounding sphere (radius R): L pi R^2 through a disc across it, from
    # each of 4 pi directions.
    p_env = 4 * np.pi ** 2 * point_lights.radius ** 2 * float(env.radiance.mean()) if env is not None else 0.0
    p_all = p_area + p_point + p_env
    if m == 0 or p_all <= 0:
        return o, d, power
    u = uniforms(key, index, 0, DIM_BOUNCE0)   # column k is dimension k
    frac_area = p_area / p_all
    is_area = u[:, DIM_SELECT] < frac_area
    is_point = ~is_area
    frac_point = 1.0 - frac_area   # without a sky, exactly as before
    if env is not None:
        frac_point = p_point / p_all
        is_env = is_point & ((u[:, DIM_SELECT] >= frac_area + frac_point) | (p_point <= 0))
        is_point &= ~is_env
        if is_env.any():
            _emit_environment(scene, env, p_env / p_all, total, u[is_env], np.nonzero(is_env)[0], o, d, power)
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
    if is_point.any():
        i = np.nonzero(is_point)[0]
        w = point_lights.intensity.mean(axis=1)
        if point_lights.has_delta_kinds:   # spots and directional lights: chosen by their flux
            w = w * point_lights.share
        pmf = w / w.sum()
        cdf = np.cumsum(pmf)
        cdf[-1] = 1.0
        u_sel = (u[i, DIM_SELECT] - frac_area) / frac_point
        k = np.minimum(np.searchsorted(cdf, u_sel, side="right"), point_lights.count - 1)
        u1, u2 = u[i, DIM_DIR1], u[i, DIM_DIR2]
        di = uniform_sphere(u1, u2)
        f = 1.0
        if toward is not None:
            da, f, aimed = aim(point_lights.position[k], None, u1, u2, toward)
            di[aimed] = da[aimed]
        d[i] = di
        o[i] = point_lights.position[k]
        if point_lights.has_delta_kinds:
            f = np.broadcast_to(np.asarray(f, dtype=np.float64), (len(i),)).copy()
            _emit_delta(point_lights, k, u[i, DIM_POS1], u[i, DIM_POS2], u1, u2,
                        np.zeros(len(i), bool) if toward is None else aimed, o, d, f, i)
        power[i] = point_lights.intensity[k] * (f * 4 * np.pi / (frac_point * pmf[k] * total))[:, None]
    return o, d, power


def _emit_environment(scene, env, frac_env: float, total: int, u: np.ndarray, i: np.ndarray,
                      o: np.ndarray, d: np.ndarray, power: np.ndarray) -> None:
    """Photons from the sky, rows i (their uniforms u): travel direction uniform over the sphere,
    origin uniform on the disc of the bounding sphere's radius R across that direction, before the
    sphere; power L(-d) 4 pi^2 R^2 / (selection x total). Never aimed at caustic bounds."""
    pl = scene.point_lights   # its bounding sphere is the scene's
    di = uniform_sphere(u[:, DIM_DIR1], u[:, DIM_DIR2])
    r, phi = pl.radius * np.sqrt(u[:, DIM_POS1]), 2 * np.pi * u[:, DIM_POS2]
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(len(i))], axis=1)
    o[i] = pl.center - 1.01 * pl.radius * di + to_world(local, di)
    d[i] = di
    power[i] = env.eval(-di) * (4 * np.pi ** 2 * pl.radius ** 2 / (frac_env * total))


def _emit_delta(lights, k: np.ndarray, u_p1: np.ndarray, u_p2: np.ndarray, u1: np.ndarray, u2: np.ndarray,
                aimed: np.ndarray, o: np.ndarray, d: np.ndarray, f: np.ndarray, i: np.ndarray) -> None:
    """Spot and directional photons among rows i (light k each), in place: ``f`` is the power factor
    against a point light's uniform 4 pi emission (power = I f 4 pi / selection).

    Spot: direction uniform in its cone (f = falloff (1 - cos cutoff) / 2), or where aimed at a
    caustic map's bounds, the aimed direction with f x falloff. Directional: origin uniform on the
    disc of the bounding sphere's radius R, on the sphere's far side from where the light travels,
    direction the light's (f = R^2 / 4, so power = E pi R^2 / selection); never aimed.
    """
    for j in np.unique(k):   # over lights, never over photons
        sel = np.nonzero(k == j)[0]
        if lights.kind[j] == SPOT:
            cone = sel[~aimed[sel]]
            cos_t = 1.0 - u1[cone] * (1.0 - lights.cos_cutoff[j])
            sin_t, phi = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t)), 2 * np.pi * u2[cone]
            local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
            d[i[cone]] = to_world(local, np.broadcast_to(lights.direction[j], local.shape))
            f[cone] = (1.0 - lights.cos_cutoff[j]) / 2
            f[sel] *= lights.falloff(j, d[i[sel]])
        elif lights.kind[j] == DIRECTIONAL:
            r, phi = lights.radius * np.sqrt(u_p1[sel]), 2 * np.pi * u_p2[sel]
            local = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(len(sel))], axis=1)
            axis = np.broadcast_to(lights.direction[j], local.shape)
            o[i[sel]] = lights.center - 1.01 * lights.radius * lights.direction[j] + to_world(local, axis)
            d[i[sel]] = lights.direction[j]
            f[sel] = lights.radius ** 2 / 4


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
