"""Scalar surface kernels for numba: what a surface does to a ray that hits it, and mirror and glass
scattering. The one source of both for camera chains, path tracing and photon tracing.

The BSDF library's kinds (conductor, roughconductor, roughdielectric, plastic, roughplastic, phong:
scene/bsdfs) are a ``LIBRARY_HIT``: a chain ends there as a request (with the shape's front
normal, so the BSDF knows which side it is seen from) and only ``pathtrace`` draws it."""

from __future__ import annotations

import math

from ..sampling.jit import jit_inline
from .materials import DIELECTRIC, DIFFUSE, FIRST_LIBRARY_KIND

# What a surface does to a ray that hits it (``surface_response``).
ABSORBS, DIFFUSE_HIT, SPECULAR_HIT, LIBRARY_HIT = 0, 1, 2, 3


@jit_inline
def arrives_front(gx, gy, gz, dx, dy, dz):
    """True where a ray travelling along (dx, dy, dz) meets the front side of normal (gx, gy, gz)."""
    return gx * dx + gy * dy + gz * dz < 0.0


@jit_inline
def leave_surface(px, py, pz, gx, gy, gz, dx, dy, dz, eps):
    """A new ray's origin: p pushed ``eps`` along the normal g to the side the direction d leaves
    to (Scene.offset runs it over arrays)."""
    e = eps if gx * dx + gy * dy + gz * dz >= 0.0 else -eps
    return px + gx * e, py + gy * e, pz + gz * e


@jit_inline
def surface_response(kind, twosided, front):
    """SPECULAR_HIT at mirror and glass; DIFFUSE_HIT at a diffuse surface met from its front (either
    side when two-sided); ABSORBS where a one-sided diffuse surface is met from behind (black, as
    in Mitsuba); LIBRARY_HIT at the BSDF library's kinds, whichever side (their BSDF decides)."""
    if kind >= FIRST_LIBRARY_KIND:
        return LIBRARY_HIT
    if kind != DIFFUSE:
        return SPECULAR_HIT
    if front or twosided:
        return DIFFUSE_HIT
    return ABSORBS


@jit_inline
def scatter_weight(kind, albedo_tab, m):
    """What a bounce off material ``m`` multiplies a path's weight by, per channel: a diffuse
    surface's albedo or a mirror's reflectance; glass 1, since it only chooses between reflection
    and refraction (``specular_direction``)."""
    if kind == DIELECTRIC:
        return 1.0, 1.0, 1.0
    return albedo_tab[m, 0], albedo_tab[m, 1], albedo_tab[m, 2]


@jit_inline
def specular_direction(ix, iy, iz, gx, gy, gz, dielectric, ior, u):
    """Outgoing direction at a mirror or glass surface.

    (ix, iy, iz): unit incoming direction, pointing at the surface; (gx, gy, gz): the shape's front
    normal. A mirror reflects. Glass reflects with probability F (Fresnel, unpolarized) and
    otherwise refracts, choosing by ``u``, so a path stays one path with weight 1 instead of a
    tree; total internal reflection always reflects. Returns (dx, dy, dz, refracted).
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
    ln = math.sqrt(tx * tx + ty * ty + tz * tz)  # divided, not multiplied: matches tests/helpers/oracles.py bit for bit
    return tx / ln, ty / ln, tz / ln, True
