"""Jitted next-event estimation: shadow rays toward sampled emitter points, and their weights.

numpy glue between Embree calls took 87 % of path-tracing time (measured on the Cornell box);
these kernels fuse it into one pass per bundle and release the GIL so tile threads scale.
"""

from __future__ import annotations

import math

from ..sampling.jit import jit, jit_inline, stream_base, uniform_at
from ..scene.lights import sample_emitter


@jit_inline
def nee_one(px, py, pz, nx, ny, nz, base, dim, scale, cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, eps):
    """One shadow ray toward a sampled emitter point: (emitter index, origin, unit direction, tmax,
    geometry factor g = G / pdf * scale); the contribution is w * Le[k] * g. An invalid sample gets
    tmax 0 and g 0.

    It returns scalars rather than writing into the callers' arrays: writing array arguments from
    an inlined helper doubled the cost of this function (measured 65 ns against 31 ns a call)."""
    # The shading normal is the geometric one: the same arithmetic, bit for bit (cos_g == cos_s).
    return nee_one_shaded(px, py, pz, nx, ny, nz, nx, ny, nz, base, dim, scale, cdf, pmf, area, n_tri,
                          t_p0, t_e1, t_e2, t_n, s_c, s_r, eps)


@jit
def nee_rays(p, n, key, index, samples, cdf, pmf, area, radiance, n_tri,
             t_p0, t_e1, t_e2, t_n, s_c, s_r, eps, o_out, d_out, tmax_out, c_out):
    """Fill shadow rays (len(p) * samples) and their unshadowed contributions.

    Row i*samples+j holds sample j of point i, drawn at dimensions 3j .. 3j+2: contribution =
    Le * G / pdf / samples, so summing visible rows per point gives E.
    """
    nee_rays_shaded(p, n, n, key, index, samples, cdf, pmf, area, radiance, n_tri,
                    t_p0, t_e1, t_e2, t_n, s_c, s_r, eps, o_out, d_out, tmax_out, c_out)


@jit
def accumulate_visible(c, visible, samples, rows, out):
    """out[rows[i]] += sum over the visible shadow rays of point i."""
    m = rows.shape[0]
    for i in range(m):
        ri = rows[i]
        for j in range(samples):
            r = i * samples + j
            if visible[r]:
                out[ri, 0] += c[r, 0]
                out[ri, 1] += c[r, 1]
                out[ri, 2] += c[r, 2]


@jit_inline
def nee_one_shaded(px, py, pz, nx, ny, nz, snx, sny, snz, base, dim, scale, cdf, pmf, area, n_tri,
                   t_p0, t_e1, t_e2, t_n, s_c, s_r, eps):
    """``nee_one`` at a point with a shading normal (sn) beside its geometric one (n, the side the
    point is seen from, scene/normals.py): the cosine is the shading normal's, and a light on the
    other side of the geometric surface adds nothing (no light leaks through it: the pbrt and
    Mitsuba 0.6 convention); the shadow ray leaves along n as ``nee_one``'s does."""
    u0 = uniform_at(base, dim)
    u1 = uniform_at(base, dim + 1)
    u2 = uniform_at(base, dim + 2)
    k, lx, ly, lz, lnx, lny, lnz, pdf_a = sample_emitter(u0, u1, u2, cdf, pmf, area, n_tri,
                                                         t_p0, t_e1, t_e2, t_n, s_c, s_r)
    dx, dy, dz = lx - px, ly - py, lz - pz
    dist2 = dx * dx + dy * dy + dz * dz
    ox, oy, oz = px, py, pz
    rx, ry, rz = nx, ny, nz
    tm, g = 0.0, 0.0
    if dist2 > 0.0:
        inv = 1.0 / math.sqrt(dist2)
        wx, wy, wz = dx * inv, dy * inv, dz * inv
        cos_s = snx * wx + sny * wy + snz * wz
        cos_g = nx * wx + ny * wy + nz * wz
        cos_l = -(lnx * wx + lny * wy + lnz * wz)
        if cos_s > 0.0 and cos_g > 0.0 and cos_l > 0.0:
            ox, oy, oz = px + nx * eps, py + ny * eps, pz + nz * eps
            sx, sy, sz = lx + lnx * eps - ox, ly + lny * eps - oy, lz + lnz * eps - oz
            tm = math.sqrt(sx * sx + sy * sy + sz * sz)
            itm = 1.0 / tm
            rx, ry, rz = sx * itm, sy * itm, sz * itm
            g = cos_s * cos_l * inv * inv / pdf_a * scale
            tm *= 1.0 - 1e-6
    return k, ox, oy, oz, rx, ry, rz, tm, g


@jit
def nee_rays_shaded(p, n, sn, key, index, samples, cdf, pmf, area, radiance, n_tri,
                    t_p0, t_e1, t_e2, t_n, s_c, s_r, eps, o_out, d_out, tmax_out, c_out):
    """``nee_rays`` with shading normals ``sn`` (``nee_one_shaded``)."""
    inv_s = 1.0 / samples
    for i in range(p.shape[0]):
        base = stream_base(key, index[i])
        for j in range(samples):
            r = i * samples + j
            k, ox, oy, oz, rx, ry, rz, tm, g = nee_one_shaded(p[i, 0], p[i, 1], p[i, 2], n[i, 0], n[i, 1], n[i, 2],
                                                              sn[i, 0], sn[i, 1], sn[i, 2], base, 3 * j, inv_s,
                                                              cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n,
                                                              s_c, s_r, eps)
            o_out[r, 0], o_out[r, 1], o_out[r, 2] = ox, oy, oz
            d_out[r, 0], d_out[r, 1], d_out[r, 2] = rx, ry, rz
            tmax_out[r] = tm
            c_out[r, 0] = radiance[k, 0] * g
            c_out[r, 1] = radiance[k, 1] * g
            c_out[r, 2] = radiance[k, 2] * g
