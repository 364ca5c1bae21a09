"""Jitted per-bounce steps of `pathtrace`: scattering at a vertex, and classifying the next hit."""

from __future__ import annotations

import math

import numpy as np

from ..sampling.jit import cosine_dir, jit, stream_base, uniform_at
from ..scene.bsdf_kernels import (ABSORBS, DIFFUSE_HIT, arrives_front, leave_surface, scatter_weight,
                                  specular_direction, surface_response)
from ..scene.materials import DIELECTRIC, DIFFUSE
from .nee_kernels import nee_one


@jit
def scatter(kind_tab, albedo_tab, ior_tab, p, nrm, wo, mat, sid, beta, diffuse_done, key, dim, ls,
            max_diff, roulette, eps, lights, shadow_o, shadow_d, shadow_tmax, shadow_rgb, ro, rd, alive, spec):
    """One bounce for every path, fused into one pass instead of dozens of numpy operations.

    Diffuse vertices within the diffuse budget emit ``ls`` shadow rays (shadow_o, shadow_d, shadow_tmax)
    with their unshadowed contributions shadow_rgb = beta * albedo/pi * Le G / pdf / ls (random dims
    dim .. dim+3ls-1).
    Then the next direction (dims from dim+3ls): diffuse cosine-weighted, beta *= albedo; mirror:
    reflect, beta *= reflectance; glass: reflect with probability F else refract (weight 1).
    Russian roulette if ``roulette``.
    """
    cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, radiance = lights
    inv_pi = 1.0 / math.pi
    inv_ls = 1.0 / ls
    for i in range(p.shape[0]):
        m = mat[i]
        k = kind_tab[m]
        nx, ny, nz = nrm[i, 0], nrm[i, 1], nrm[i, 2]
        is_diff = k == DIFFUSE
        within = max_diff < 0 or diffuse_done[i] < max_diff
        do_nee = is_diff and within and len(cdf) > 0
        base = stream_base(key, sid[i])
        if do_nee:
            w0 = beta[i, 0] * albedo_tab[m, 0] * inv_pi
            w1 = beta[i, 1] * albedo_tab[m, 1] * inv_pi
            w2 = beta[i, 2] * albedo_tab[m, 2] * inv_pi
        for j in range(ls):
            r = i * ls + j
            if do_nee:
                kl, ox, oy, oz, rx, ry, rz, tm, g = nee_one(p[i, 0], p[i, 1], p[i, 2], nx, ny, nz, base, dim + 3 * j,
                                                            inv_ls, cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n,
                                                            s_c, s_r, eps)
                shadow_o[r, 0], shadow_o[r, 1], shadow_o[r, 2] = ox, oy, oz
                shadow_d[r, 0], shadow_d[r, 1], shadow_d[r, 2] = rx, ry, rz
                shadow_tmax[r] = tm
                shadow_rgb[r, 0] = w0 * radiance[kl, 0] * g
                shadow_rgb[r, 1] = w1 * radiance[kl, 1] * g
                shadow_rgb[r, 2] = w2 * radiance[kl, 2] * g
            else:
                shadow_tmax[r] = 0.0
                shadow_rgb[r, 0], shadow_rgb[r, 1], shadow_rgb[r, 2] = 0.0, 0.0, 0.0
                shadow_o[r, 0], shadow_o[r, 1], shadow_o[r, 2] = 0.0, 0.0, 0.0
                shadow_d[r, 0], shadow_d[r, 1], shadow_d[r, 2] = 0.0, 0.0, 1.0
        alive[i] = (not is_diff) or within
        if is_diff:
            diffuse_done[i] += 1
        dim2 = dim + 3 * ls
        u1 = uniform_at(base, dim2)
        u2 = uniform_at(base, dim2 + 1)
        if is_diff:
            dx, dy, dz = cosine_dir(u1, u2, nx, ny, nz)
        else:
            # The incoming direction points at the surface; nrm is the shape's front normal here.
            dx, dy, dz, _ = specular_direction(-wo[i, 0], -wo[i, 1], -wo[i, 2], nx, ny, nz, k == DIELECTRIC,
                                               ior_tab[m], uniform_at(base, dim2 + 2))
        spec[i] = not is_diff
        f0, f1, f2 = scatter_weight(k, albedo_tab, m)
        beta[i, 0] *= f0
        beta[i, 1] *= f1
        beta[i, 2] *= f2
        if roulette:
            q = min(max(beta[i, 0], beta[i, 1], beta[i, 2]), 0.95)
            if uniform_at(base, dim2 + 3) >= q:
                alive[i] = False
            elif q > 0.0:
                beta[i, 0] /= q
                beta[i, 1] /= q
                beta[i, 2] /= q
        if max(beta[i, 0], beta[i, 1], beta[i, 2]) <= 0.0:
            alive[i] = False
        rd[i, 0], rd[i, 1], rd[i, 2] = dx, dy, dz
        ro[i, 0], ro[i, 1], ro[i, 2] = leave_surface(p[i, 0], p[i, 1], p[i, 2], nx, ny, nz, dx, dy, dz, eps)


@jit
def classify_hits(hit, shape, ng, material, rd, spec, beta, rows, shape_radiance, kind_tab, twosided_tab,
                  out, keep, nrm, wo):
    """Add emitters reached after specular bounces; decide which paths continue and their normals.

    Diffuse hits keep the normal on the arriving side; specular hits keep the shape's front normal.
    Paths end where ``surface_response`` absorbs.
    """
    for i in range(hit.shape[0]):
        wo[i, 0], wo[i, 1], wo[i, 2] = -rd[i, 0], -rd[i, 1], -rd[i, 2]
        keep[i] = False
        if not hit[i]:
            continue
        gx, gy, gz = ng[i, 0], ng[i, 1], ng[i, 2]
        front = arrives_front(gx, gy, gz, rd[i, 0], rd[i, 1], rd[i, 2])
        s = shape[i]
        if spec[i] and front:
            r = rows[i]
            out[r, 0] += beta[i, 0] * shape_radiance[s, 0]
            out[r, 1] += beta[i, 1] * shape_radiance[s, 1]
            out[r, 2] += beta[i, 2] * shape_radiance[s, 2]
        m = material[i]
        response = surface_response(kind_tab[m], twosided_tab[m], front)
        if response == ABSORBS:
            continue
        keep[i] = True
        if response == DIFFUSE_HIT and not front:
            gx, gy, gz = -gx, -gy, -gz
        nrm[i, 0], nrm[i, 1], nrm[i, 2] = gx, gy, gz


@jit
def compact(keep, row, beta, sid, diffuse_done, position, nrm, wo, material):
    """The surviving paths' state, packed in order (one pass instead of eight fancy-index copies)."""
    n = 0
    for i in range(keep.shape[0]):
        n += keep[i]
    r2 = np.empty(n, row.dtype)
    b2 = np.empty((n, 3))
    s2 = np.empty(n, sid.dtype)
    d2 = np.empty(n, diffuse_done.dtype)
    p2, n2, w2 = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    m2 = np.empty(n, material.dtype)
    j = 0
    for i in range(keep.shape[0]):
        if not keep[i]:
            continue
        r2[j], s2[j], d2[j], m2[j] = row[i], sid[i], diffuse_done[i], material[i]
        for c in range(3):
            b2[j, c] = beta[i, c]
            p2[j, c] = position[i, c]
            n2[j, c] = nrm[i, c]
            w2[j, c] = wo[i, c]
        j += 1
    return r2, b2, s2, d2, p2, n2, w2, m2
