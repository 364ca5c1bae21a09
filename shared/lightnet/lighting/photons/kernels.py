"""Jitted per-bounce step of photon tracing: store, scatter, roulette and offset in one pass.

``tracing.trace_photons`` spent 85 % of its time in the numpy glue between ``intersect``
calls (measured on the Cornell box's global map); this kernel does what that glue did, row by
row, drawing the same random numbers (``uniform(key, photon index, dim)``) for the same decisions.
"""

from __future__ import annotations

from ...sampling.jit import cosine_dir, jit, stream_base, uniform_at
from ...scene.bsdf_kernels import (ABSORBS, DIFFUSE_HIT, arrives_front, leave_surface, scatter_weight,
                                   specular_direction, surface_response)
from ...scene.materials import DIELECTRIC


@jit
def photon_bounce(hit, position, ng, material, d, idx, power, specular, n_diffuse,
                  kind_tab, albedo_tab, ior_tab, twosided_tab, key, dim, caustic, exclude_direct, last, eps,
                  s_idx, s_pos, s_dir, s_pow, s_nrm, new_o, new_d):
    """One bounce for every photon row; returns (rows stored in s_* [:count], rows alive).

    Stores at diffuse hits (caustic map: only after a specular bounce; ``exclude_direct``: not at
    a path's first diffuse hit) with the power the photon arrived with, then scatters: diffuse by
    roulette on the largest albedo channel (dims dim, dim+1 direction, dim+2 roulette), mirror
    reflects (power x reflectance), glass reflects or refracts by Fresnel roulette (dim). The
    photons still alive are compacted in order into the first rows of ``idx``, ``power``,
    ``specular``, ``n_diffuse`` (in place) and of the next rays ``new_o``, ``new_d``. Misses
    leave; where ``surface_response`` absorbs, the photon ends.
    """
    count = 0
    out = 0
    for i in range(hit.shape[0]):
        if not hit[i]:
            continue
        m = material[i]
        k = kind_tab[m]
        gx, gy, gz = ng[i, 0], ng[i, 1], ng[i, 2]
        ix, iy, iz = d[i, 0], d[i, 1], d[i, 2]
        front = arrives_front(gx, gy, gz, ix, iy, iz)
        response = surface_response(k, twosided_tab[m], front)
        if response == ABSORBS:
            continue
        is_diff = response == DIFFUSE_HIT
        if is_diff:
            if caustic:
                store = specular[i]
            elif exclude_direct:
                store = n_diffuse[i] >= 1
            else:
                store = True
            if store:
                s_idx[count] = idx[i]
                for j in range(3):
                    s_pos[count, j] = position[i, j]
                    s_dir[count, j] = d[i, j]
                    s_pow[count, j] = power[i, j]
                if front:
                    s_nrm[count, 0], s_nrm[count, 1], s_nrm[count, 2] = gx, gy, gz
                else:
                    s_nrm[count, 0], s_nrm[count, 1], s_nrm[count, 2] = -gx, -gy, -gz
                count += 1
        if last or (caustic and is_diff):
            continue
        base = stream_base(key, idx[i])
        u0 = uniform_at(base, dim)
        live = True
        if is_diff:
            a0, a1, a2 = albedo_tab[m, 0], albedo_tab[m, 1], albedo_tab[m, 2]
            q = min(max(a0, a1, a2), 1.0)
            live = uniform_at(base, dim + 2) < q
            nx, ny, nz = (gx, gy, gz) if front else (-gx, -gy, -gz)
            dx, dy, dz = cosine_dir(u0, uniform_at(base, dim + 1), nx, ny, nz)
            sq = q if q > 0.0 else 1.0
            power[i, 0] *= a0 / sq
            power[i, 1] *= a1 / sq
            power[i, 2] *= a2 / sq
            n_diffuse[i] += 1
        else:
            dx, dy, dz = _specular(k, m, albedo_tab, ior_tab, power, i, ix, iy, iz, gx, gy, gz, u0)
            specular[i] = True
        if not live or max(power[i, 0], power[i, 1], power[i, 2]) <= 0.0:
            continue
        j = out   # j <= i: row j was already read
        out += 1
        idx[j] = idx[i]
        power[j, 0], power[j, 1], power[j, 2] = power[i, 0], power[i, 1], power[i, 2]
        specular[j] = specular[i]
        n_diffuse[j] = n_diffuse[i]
        new_d[j, 0], new_d[j, 1], new_d[j, 2] = dx, dy, dz
        new_o[j, 0], new_o[j, 1], new_o[j, 2] = leave_surface(position[i, 0], position[i, 1], position[i, 2],
                                                              gx, gy, gz, dx, dy, dz, eps)
    return count, out


@jit
def _specular(k, m, albedo_tab, ior_tab, power, i, ix, iy, iz, gx, gy, gz, u):
    """Mirror or glass at row i (a rarely taken branch, kept out of the diffuse loop body):
    the new direction; power scaled by a mirror's reflectance, unchanged through glass."""
    dx, dy, dz, _ = specular_direction(ix, iy, iz, gx, gy, gz, k == DIELECTRIC, ior_tab[m], u)
    f0, f1, f2 = scatter_weight(k, albedo_tab, m)
    power[i, 0] *= f0
    power[i, 1] *= f1
    power[i, 2] *= f2
    return dx, dy, dz
