"""Scalar specular scattering for numba kernels (the same physics as bsdf.scatter_specular)."""

from __future__ import annotations

import math

from ..sampling.jit import jit_inline


@jit_inline
def specular_direction(ix, iy, iz, gx, gy, gz, dielectric, ior, u):
    """Outgoing direction at a mirror or glass surface.

    (ix, iy, iz): unit incoming direction, pointing at the surface; (gx, gy, gz): the shape's front
    normal. A mirror reflects. Glass reflects with probability F (Fresnel, unpolarized) and
    otherwise refracts, choosing by ``u``; total internal reflection always reflects. Returns
    (dx, dy, dz, refracted).
    """
    c = ix * gx + iy * gy + iz * gz
    entering = c < 0.0
    nx, ny, nz = (gx, gy, gz) if entering else (-gx, -gy, -gz)
    cos_i = abs(c)
    dx, dy, dz = ix + 2.0 * cos_i * nx, iy + 2.0 * cos_i * ny, iz + 2.0 * cos_i * nz
    if not dielectric:
        return dx, dy, dz, False
    eta = ior if entering else 1.0 / ior
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    if sin2_t >= 1.0:
        return dx, dy, dz, False
    cos_t = math.sqrt(1.0 - sin2_t)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    if u < 0.5 * (rs * rs + rp * rp):
        return dx, dy, dz, False
    a = cos_i / eta - cos_t
    tx, ty, tz = ix / eta + a * nx, iy / eta + a * ny, iz / eta + a * nz
    ln = math.sqrt(tx * tx + ty * ty + tz * tz)  # divided, not multiplied: matches bsdf.py bit for bit
    return tx / ln, ty / ln, tz / ln, True
