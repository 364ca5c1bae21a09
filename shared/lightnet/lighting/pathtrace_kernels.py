"""Jitted per-bounce steps of `pathtrace`: scattering at a vertex, and classifying the next hit."""

from __future__ import annotations

import math

import numpy as np

from ..sampling.jit import cosine_dir, jit, jit_inline, stream_base, tangents, uniform_at
from ..scene.bsdf_kernels import (ABSORBS, DIFFUSE_HIT, arrives_front, leave_surface, scatter_weight,
                                  specular_direction, surface_response)
from ..scene.bsdfs.dispatch import bsdf_eval, bsdf_pdf, bsdf_sample
from ..scene.lights import sample_emitter
from ..scene.materials import DIELECTRIC, DIFFUSE, FIRST_LIBRARY_KIND
from .nee_kernels import nee_one, nee_one_shaded


@jit_inline
def _to_local(x, y, z, tx, ty, tz, sx, sy, sz, nx, ny, nz):
    return x * tx + y * ty + z * tz, x * sx + y * sy + z * sz, x * nx + y * ny + z * nz


@jit_inline
def library_nee(kind, prm, px, py, pz, nx, ny, nz, wlx, wly, wlz, base, dim, ls, cdf, pmf, area, n_tri,
                t_p0, t_e1, t_e2, t_n, s_c, s_r, eps):
    """One shadow ray from a BSDF-library vertex toward a sampled emitter point, weighted by MIS
    (power heuristic, ``ls`` light samples against one BSDF sample): (emitter index, origin,
    direction, tmax, f cos / pdf_light * w / ls per channel). tmax 0 where the sample adds nothing.
    wl: the viewer direction in the local frame of normal n (the shape's front normal)."""
    k, lx, ly, lz, lnx, lny, lnz, pdf_a = sample_emitter(uniform_at(base, dim), uniform_at(base, dim + 1),
                                                         uniform_at(base, dim + 2), cdf, pmf, area, n_tri,
                                                         t_p0, t_e1, t_e2, t_n, s_c, s_r)
    dx, dy, dz = lx - px, ly - py, lz - pz
    dist2 = dx * dx + dy * dy + dz * dz
    if dist2 <= 0.0:
        return k, px, py, pz, nx, ny, nz, 0.0, 0.0, 0.0, 0.0
    inv = 1.0 / math.sqrt(dist2)
    wx, wy, wz = dx * inv, dy * inv, dz * inv
    cos_l = -(lnx * wx + lny * wy + lnz * wz)
    if cos_l <= 0.0:
        return k, px, py, pz, nx, ny, nz, 0.0, 0.0, 0.0, 0.0
    tx, ty, tz, sx, sy, sz = tangents(nx, ny, nz)
    ix, iy, iz = _to_local(wx, wy, wz, tx, ty, tz, sx, sy, sz, nx, ny, nz)
    f0, f1, f2 = bsdf_eval(kind, prm, ix, iy, iz, wlx, wly, wlz)
    if f0 <= 0.0 and f1 <= 0.0 and f2 <= 0.0:
        return k, px, py, pz, nx, ny, nz, 0.0, 0.0, 0.0, 0.0
    pdf_l = pdf_a * dist2 / cos_l
    pdf_b = bsdf_pdf(kind, prm, ix, iy, iz, wlx, wly, wlz)
    nl = ls * pdf_l
    w = nl * nl / (nl * nl + pdf_b * pdf_b) / (pdf_l * ls)
    ox, oy, oz = leave_surface(px, py, pz, nx, ny, nz, wx, wy, wz, eps)
    qx, qy, qz = lx + lnx * eps - ox, ly + lny * eps - oy, lz + lnz * eps - oz
    tm = math.sqrt(qx * qx + qy * qy + qz * qz)
    itm = 1.0 / tm
    return k, ox, oy, oz, qx * itm, qy * itm, qz * itm, tm * (1.0 - 1e-6), f0 * w, f1 * w, f2 * w


@jit
def scatter(kind_tab, albedo_tab, ior_tab, params_tab, p, nrm, wo, mat, sid, beta, diffuse_done, key, dim, ls,
            max_diff, roulette, eps, lights, shadow_o, shadow_d, shadow_tmax, shadow_rgb, ro, rd, alive, spec,
            mis_pdf, snrm, shaded):
    """One bounce for every path, fused into one pass instead of dozens of numpy operations.

    Diffuse vertices within the diffuse budget emit ``ls`` shadow rays (shadow_o, shadow_d, shadow_tmax)
    with their unshadowed contributions shadow_rgb = beta * albedo/pi * Le G / pdf / ls (random dims
    dim .. dim+3ls-1).
    Then the next direction (dims from dim+3ls): diffuse cosine-weighted, beta *= albedo; mirror:
    reflect, beta *= reflectance; glass: reflect with probability F else refract (weight 1).
    BSDF-library kinds (nrm: the front normal): ``ls`` shadow rays weighted by MIS against the BSDF
    sample, then the BSDF's own sample (beta *= its weight); mis_pdf = its pdf where the next
    hit's emission must be MIS-weighted (0 at delta lobes and at the other kinds).
    Russian roulette if ``roulette``.
    ``shaded`` (the scene has shading normals, scene/normals.py): at diffuse vertices ``snrm`` (on
    the side of nrm) gives the cosines and the sampling frame; a light or a sampled direction on
    the other side of the geometric surface adds nothing, and a vertex whose viewer is below the
    shading hemisphere reflects nothing (Mitsuba 3's diffuse BSDF). Without, snrm is not read.
    """
    cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, radiance = lights
    inv_pi = 1.0 / math.pi
    inv_ls = 1.0 / ls
    for i in range(p.shape[0]):
        m = mat[i]
        k = kind_tab[m]
        nx, ny, nz = nrm[i, 0], nrm[i, 1], nrm[i, 2]
        mis_pdf[i] = 0.0
        if k >= FIRST_LIBRARY_KIND:
            _library_vertex(i, k, params_tab[m], p, nx, ny, nz, wo, sid, beta, key, dim, ls, roulette, eps,
                            cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, radiance,
                            shadow_o, shadow_d, shadow_tmax, shadow_rgb, ro, rd, alive, spec, mis_pdf)
            continue
        is_diff = k == DIFFUSE
        within = max_diff < 0 or diffuse_done[i] < max_diff
        do_nee = is_diff and within and len(cdf) > 0
        snx, sny, snz = nx, ny, nz
        black = False
        if shaded and is_diff:
            snx, sny, snz = snrm[i, 0], snrm[i, 1], snrm[i, 2]
            black = wo[i, 0] * snx + wo[i, 1] * sny + wo[i, 2] * snz <= 0.0
            do_nee = do_nee and not black
        base = stream_base(key, sid[i])
        if do_nee:
            w0 = beta[i, 0] * albedo_tab[m, 0] * inv_pi
            w1 = beta[i, 1] * albedo_tab[m, 1] * inv_pi
            w2 = beta[i, 2] * albedo_tab[m, 2] * inv_pi
        for j in range(ls):
            r = i * ls + j
            if do_nee:
                if shaded:
                    kl, ox, oy, oz, rx, ry, rz, tm, g = nee_one_shaded(
                        p[i, 0], p[i, 1], p[i, 2], nx, ny, nz, snx, sny, snz, base, dim + 3 * j, inv_ls,
                        cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, eps)
                else:
                    kl, ox, oy, oz, rx, ry, rz, tm, g = nee_one(p[i, 0], p[i, 1], p[i, 2], nx, ny, nz, base,
                                                                dim + 3 * j, inv_ls, cdf, pmf, area, n_tri,
                                                                t_p0, t_e1, t_e2, t_n, s_c, s_r, eps)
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
            dx, dy, dz = cosine_dir(u1, u2, snx, sny, snz)
            if shaded and (black or dx * nx + dy * ny + dz * nz <= 0.0):
                alive[i] = False   # below the geometric surface (or a black vertex): no leak through it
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


@jit   # called, not inlined: only BSDF-library vertices pay the call
def _library_vertex(i, k, prm, p, nx, ny, nz, wo, sid, beta, key, dim, ls, roulette, eps,
                    cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, radiance,
                    shadow_o, shadow_d, shadow_tmax, shadow_rgb, ro, rd, alive, spec, mis_pdf):
    """``scatter`` at a vertex of a BSDF-library kind: MIS-weighted shadow rays, then the BSDF sample."""
    base = stream_base(key, sid[i])
    tx, ty, tz, sx, sy, sz = tangents(nx, ny, nz)
    wlx, wly, wlz = _to_local(wo[i, 0], wo[i, 1], wo[i, 2], tx, ty, tz, sx, sy, sz, nx, ny, nz)
    for j in range(ls):
        r = i * ls + j
        if len(cdf) > 0:
            kl, ox, oy, oz, dx, dy, dz, tm, c0, c1, c2 = library_nee(
                k, prm, p[i, 0], p[i, 1], p[i, 2], nx, ny, nz, wlx, wly, wlz, base, dim + 3 * j, ls,
                cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, eps)
        else:
            kl, ox, oy, oz, dx, dy, dz, tm, c0, c1, c2 = 0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0
        shadow_o[r, 0], shadow_o[r, 1], shadow_o[r, 2] = ox, oy, oz
        shadow_d[r, 0], shadow_d[r, 1], shadow_d[r, 2] = dx, dy, dz
        shadow_tmax[r] = tm
        if tm > 0.0:
            shadow_rgb[r, 0] = beta[i, 0] * c0 * radiance[kl, 0]
            shadow_rgb[r, 1] = beta[i, 1] * c1 * radiance[kl, 1]
            shadow_rgb[r, 2] = beta[i, 2] * c2 * radiance[kl, 2]
        else:
            shadow_rgb[r, 0], shadow_rgb[r, 1], shadow_rgb[r, 2] = 0.0, 0.0, 0.0
    dim2 = dim + 3 * ls
    ix, iy, iz, w0, w1, w2, pdf, delta = bsdf_sample(k, prm, wlx, wly, wlz, uniform_at(base, dim2 + 2),
                                                     uniform_at(base, dim2), uniform_at(base, dim2 + 1))
    dx = tx * ix + sx * iy + nx * iz
    dy = ty * ix + sy * iy + ny * iz
    dz = tz * ix + sz * iy + nz * iz
    spec[i] = delta
    mis_pdf[i] = 0.0 if delta else pdf
    beta[i, 0] *= w0
    beta[i, 1] *= w1
    beta[i, 2] *= w2
    alive[i] = pdf > 0.0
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
                  out, keep, nrm, wo, t, mis_pdf, inv_power, ls):
    """Add emitters reached after specular bounces, and after BSDF-library bounces weighted by MIS
    (mis_pdf > 0: the BSDF sample's pdf against ``ls`` light samples of pdf mean(Le) / power per
    unit area, ``inv_power`` = 1 / sum over emitters of area * mean(Le)); decide which paths
    continue and their normals.

    Diffuse hits keep the normal on the arriving side; specular and BSDF-library hits keep the
    shape's front normal. Paths end where ``surface_response`` absorbs.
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
        elif mis_pdf[i] > 0.0 and front:
            le = (shape_radiance[s, 0] + shape_radiance[s, 1] + shape_radiance[s, 2]) / 3.0
            if le > 0.0:
                cos_l = -(gx * rd[i, 0] + gy * rd[i, 1] + gz * rd[i, 2])
                pdf_l = ls * le * inv_power * t[i] * t[i] / cos_l
                pb = mis_pdf[i]
                w = pb * pb / (pb * pb + pdf_l * pdf_l)
                r = rows[i]
                out[r, 0] += beta[i, 0] * shape_radiance[s, 0] * w
                out[r, 1] += beta[i, 1] * shape_radiance[s, 1] * w
                out[r, 2] += beta[i, 2] * shape_radiance[s, 2] * w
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


@jit
def library_point_light(kind_tab, params_tab, mat, p, nrm, wo, beta, lp, intensity, eps, o, d, tmax, c):
    """Shadow rays from BSDF-library vertices to one point light and their unshadowed contributions
    beta * f cos * I / r^2 (tmax 0 where nothing arrives)."""
    for i in range(p.shape[0]):
        m = mat[i]
        nx, ny, nz = nrm[i, 0], nrm[i, 1], nrm[i, 2]
        dx, dy, dz = lp[0] - p[i, 0], lp[1] - p[i, 1], lp[2] - p[i, 2]
        dist2 = dx * dx + dy * dy + dz * dz
        tmax[i] = 0.0
        c[i, 0], c[i, 1], c[i, 2] = 0.0, 0.0, 0.0
        o[i, 0], o[i, 1], o[i, 2] = p[i, 0], p[i, 1], p[i, 2]
        d[i, 0], d[i, 1], d[i, 2] = 0.0, 0.0, 1.0
        if dist2 <= 0.0:
            continue
        inv = 1.0 / math.sqrt(dist2)
        wx, wy, wz = dx * inv, dy * inv, dz * inv
        tx, ty, tz, sx, sy, sz = tangents(nx, ny, nz)
        wlx, wly, wlz = _to_local(wo[i, 0], wo[i, 1], wo[i, 2], tx, ty, tz, sx, sy, sz, nx, ny, nz)
        ix, iy, iz = _to_local(wx, wy, wz, tx, ty, tz, sx, sy, sz, nx, ny, nz)
        f0, f1, f2 = bsdf_eval(kind_tab[m], params_tab[m], ix, iy, iz, wlx, wly, wlz)
        if f0 <= 0.0 and f1 <= 0.0 and f2 <= 0.0:
            continue
        ox, oy, oz = leave_surface(p[i, 0], p[i, 1], p[i, 2], nx, ny, nz, wx, wy, wz, eps)
        qx, qy, qz = lp[0] - ox, lp[1] - oy, lp[2] - oz
        tm = math.sqrt(qx * qx + qy * qy + qz * qz)
        o[i, 0], o[i, 1], o[i, 2] = ox, oy, oz
        d[i, 0], d[i, 1], d[i, 2] = qx / tm, qy / tm, qz / tm
        tmax[i] = tm * (1.0 - 1e-4)
        s = 1.0 / dist2
        c[i, 0] = beta[i, 0] * f0 * intensity[0] * s
        c[i, 1] = beta[i, 1] * f1 * intensity[1] * s
        c[i, 2] = beta[i, 2] * f2 * intensity[2] * s
