"""Jitted completion of hit records: analytic spheres merged with Embree's triangle hits."""

from __future__ import annotations

import math

from ..sampling.jit import jit, jit_inline


@jit_inline
def sphere_t(ox, oy, oz, dx, dy, dz, cx, cy, cz, r):
    """Distance along the ray to the nearest sphere hit beyond 1e-7, or inf."""
    px, py, pz = ox - cx, oy - cy, oz - cz
    b = px * dx + py * dy + pz * dz
    dd = dx * dx + dy * dy + dz * dz
    c = px * px + py * py + pz * pz - r * r
    disc = b * b - dd * c
    if disc < 0.0:
        return math.inf
    sq = math.sqrt(disc)
    t0 = (-b - sq) / dd
    if t0 > 1e-7:
        return t0
    t1 = (-b + sq) / dd
    return t1 if t1 > 1e-7 else math.inf


@jit
def finish_hits(o, d, prim_in, tmax, tri_p0, tri_shape, tri_normal, sph_c, sph_r, sph_shape, shape_material,
                hit, t, position, ng, shape, prim, material):
    """Fill the Hits arrays from Embree's primitive ids and an exact test against every sphere.

    The distance to a triangle is that to its plane (Embree already decided the ray hits it)."""
    n_spheres = sph_r.shape[0]
    for i in range(o.shape[0]):
        best = math.inf
        hit_shape = -1
        tri = prim_in[i]
        if tri >= 0:
            den = d[i, 0] * tri_normal[tri, 0] + d[i, 1] * tri_normal[tri, 1] + d[i, 2] * tri_normal[tri, 2]
            if den != 0.0:
                best = ((tri_p0[tri, 0] - o[i, 0]) * tri_normal[tri, 0]
                        + (tri_p0[tri, 1] - o[i, 1]) * tri_normal[tri, 1]
                        + (tri_p0[tri, 2] - o[i, 2]) * tri_normal[tri, 2]) / den
                hit_shape = tri_shape[tri]
            else:
                tri = -1
        sphere = -1
        for k in range(n_spheres):
            tk = sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2],
                          sph_c[k, 0], sph_c[k, 1], sph_c[k, 2], sph_r[k])
            if tk < best and tk < tmax[i]:
                best = tk
                sphere = k
        if sphere >= 0:
            hit_shape = sph_shape[sphere]
            tri = -1
        hit[i] = hit_shape >= 0
        shape[i] = hit_shape
        prim[i] = tri
        if hit_shape < 0:
            t[i] = math.inf
            material[i] = -1
            position[i, 0], position[i, 1], position[i, 2] = o[i, 0], o[i, 1], o[i, 2]
            ng[i, 0], ng[i, 1], ng[i, 2] = 0.0, 0.0, 0.0
            continue
        t[i] = best
        material[i] = shape_material[hit_shape]
        px, py, pz = o[i, 0] + d[i, 0] * best, o[i, 1] + d[i, 1] * best, o[i, 2] + d[i, 2] * best
        position[i, 0], position[i, 1], position[i, 2] = px, py, pz
        if sphere >= 0:
            r = sph_r[sphere]
            ng[i, 0] = (px - sph_c[sphere, 0]) / r
            ng[i, 1] = (py - sph_c[sphere, 1]) / r
            ng[i, 2] = (pz - sph_c[sphere, 2]) / r
        else:
            ng[i, 0], ng[i, 1], ng[i, 2] = tri_normal[tri, 0], tri_normal[tri, 1], tri_normal[tri, 2]


@jit
def any_sphere_before(o, d, tmax, sph_c, sph_r, occ):
    """occ[i] |= some sphere lies on the ray before tmax[i]."""
    for i in range(o.shape[0]):
        if occ[i]:
            continue
        for k in range(sph_r.shape[0]):
            tk = sphere_t(o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2],
                          sph_c[k, 0], sph_c[k, 1], sph_c[k, 2], sph_r[k])
            if tk < tmax[i]:
                occ[i] = True
                break
