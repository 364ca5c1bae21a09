"""Isotropic GGX and Beckmann microfacet distributions with visible-normal sampling, as scalar
numba kernels (local shading frame, z the normal).

Sampling draws the distribution of normals visible from a direction v, D_v(m) = G1(v, m)
max(0, v.m) D(m) / v.z: GGX in closed form (Heitz 2018, "Sampling the GGX Distribution of Visible
Normals"), Beckmann by inverting its slope CDF numerically (Jakob 2014, as Mitsuba 0.6's
``sampleVisible11``) to float64 precision. Both use the exact Smith G1 (Beckmann's with erf, not
Walter's rational fit), so the pdf matches the sampler exactly (the chi-square tests check it).
"""

from __future__ import annotations

import math

from ...sampling.jit import jit_inline
from .kinds import BECKMANN

_SQRT_PI_INV = 1.0 / math.sqrt(math.pi)


@jit_inline
def erfinv(y):
    """Inverse error function on (-1, 1): Giles' single-precision fit refined by two Newton steps."""
    if y <= -1.0:
        return -math.inf
    if y >= 1.0:
        return math.inf
    w = -math.log((1.0 - y) * (1.0 + y))
    if w < 5.0:
        w -= 2.5
        p = 2.81022636e-08
        p = 3.43273939e-07 + p * w
        p = -3.5233877e-06 + p * w
        p = -4.39150654e-06 + p * w
        p = 0.00021858087 + p * w
        p = -0.00125372503 + p * w
        p = -0.00417768164 + p * w
        p = 0.246640727 + p * w
        p = 1.50140941 + p * w
    else:
        w = math.sqrt(w) - 3.0
        p = -0.000200214257
        p = 0.000100950558 + p * w
        p = 0.00134934322 + p * w
        p = -0.00367342844 + p * w
        p = 0.00573950773 + p * w
        p = -0.0076224613 + p * w
        p = 0.00943887047 + p * w
        p = 1.00167406 + p * w
        p = 2.83297682 + p * w
    x = p * y
    for _ in range(2):
        x -= (math.erf(x) - y) / (2.0 * _SQRT_PI_INV * math.exp(-x * x))
    return x


@jit_inline
def distribution_d(dist, a, mx, my, mz):
    """D(m): microfacet normal density per solid angle (projected-area normalized)."""
    if mz <= 0.0:
        return 0.0
    a2 = a * a
    if dist == BECKMANN:
        c2 = mz * mz
        return math.exp(-(mx * mx + my * my) / (c2 * a2)) / (math.pi * a2 * c2 * c2)
    r = (mx * mx + my * my) / a2 + mz * mz
    return 1.0 / (math.pi * a2 * r * r)


@jit_inline
def smith_g1(dist, a, vx, vy, vz, mx, my, mz):
    """Smith's masking of direction v for microfacet normal m (0 where v sees m's back)."""
    if (vx * mx + vy * my + vz * mz) * vz <= 0.0:
        return 0.0
    xy2 = vx * vx + vy * vy
    if xy2 <= 0.0:
        return 1.0
    t2 = a * a * xy2 / (vz * vz)   # (alpha tan theta)^2
    if dist == BECKMANN:
        b = 1.0 / math.sqrt(t2)
        lam = 0.5 * (math.erf(b) - 1.0) + math.exp(-b * b) / (2.0 * b) * _SQRT_PI_INV
        return 1.0 / (1.0 + lam)
    return 2.0 / (1.0 + math.sqrt(1.0 + t2))


@jit_inline
def visible_pdf(dist, a, vx, vy, vz, mx, my, mz):
    """Density of ``sample_visible`` from v (v.z > 0) at normal m, per solid angle of m."""
    d = vx * mx + vy * my + vz * mz
    if vz <= 0.0 or d <= 0.0:
        return 0.0
    return distribution_d(dist, a, mx, my, mz) * smith_g1(dist, a, vx, vy, vz, mx, my, mz) * d / vz


@jit_inline
def _beckmann_slopes(cos_t, u1, u2):
    """Slopes of a normal visible from a direction of cosine ``cos_t`` for alpha 1 (Jakob 2014)."""
    if cos_t > 0.99999999:
        r = math.sqrt(-math.log(max(1.0 - u1, 1e-300)))
        phi = 2.0 * math.pi * u2
        return r * math.cos(phi), r * math.sin(phi)
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    tan_t = sin_t / cos_t
    cot_t = 1.0 / tan_t
    # The CDF of the x slope, parameterized by b = erf(slope): bisection-safeguarded Newton.
    lo, hi = -1.0, math.erf(cot_t)
    x = min(max(u1, 1e-12), 1.0 - 1e-12)
    norm = 1.0 / (1.0 + hi + _SQRT_PI_INV * tan_t * math.exp(-cot_t * cot_t))
    theta = math.acos(cos_t)
    fit = 1.0 + theta * (-0.876 + theta * (0.4265 - 0.0594 * theta))
    b = hi - (1.0 + hi) * math.pow(1.0 - x, fit)
    for _ in range(64):
        if not (lo <= b <= hi):
            b = 0.5 * (lo + hi)
        ie = erfinv(b)
        value = norm * (1.0 + b + _SQRT_PI_INV * tan_t * math.exp(-ie * ie)) - x
        if abs(value) < 1e-13:
            break
        if value > 0.0:
            hi = b
        else:
            lo = b
        deriv = norm * (1.0 - ie * tan_t)
        b = b - value / deriv if deriv != 0.0 else 0.5 * (lo + hi)
    sx = erfinv(b)
    sy = erfinv(2.0 * min(max(u2, 1e-12), 1.0 - 1e-12) - 1.0)
    return sx, sy


@jit_inline
def sample_visible(dist, a, vx, vy, vz, u1, u2):
    """A microfacet normal m drawn from D_v (v.z > 0); returns (mx, my, mz)."""
    # Stretch v to the configuration of alpha 1.
    sx, sy, sz = a * vx, a * vy, vz
    inv = 1.0 / math.sqrt(sx * sx + sy * sy + sz * sz)
    sx, sy, sz = sx * inv, sy * inv, sz * inv
    if dist == BECKMANN:
        r = math.sqrt(sx * sx + sy * sy)
        cp, sp = (sx / r, sy / r) if r > 0.0 else (1.0, 0.0)
        px, py = _beckmann_slopes(sz, u1, u2)
        qx = cp * px - sp * py
        qy = sp * px + cp * py
        mx, my, mz = -qx * a, -qy * a, 1.0
        inv = 1.0 / math.sqrt(mx * mx + my * my + 1.0)
        return mx * inv, my * inv, inv
    lensq = sx * sx + sy * sy
    if lensq > 0.0:
        il = 1.0 / math.sqrt(lensq)
        t1x, t1y, t1z = -sy * il, sx * il, 0.0
    else:
        t1x, t1y, t1z = 1.0, 0.0, 0.0
    t2x, t2y, t2z = sy * t1z - sz * t1y, sz * t1x - sx * t1z, sx * t1y - sy * t1x
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    p1, p2 = r * math.cos(phi), r * math.sin(phi)
    s = 0.5 * (1.0 + sz)
    p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
    p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    nx = p1 * t1x + p2 * t2x + p3 * sx
    ny = p1 * t1y + p2 * t2y + p3 * sy
    nz = p1 * t1z + p2 * t2z + p3 * sz
    mx, my, mz = a * nx, a * ny, max(nz, 1e-12)
    inv = 1.0 / math.sqrt(mx * mx + my * my + mz * mz)
    return mx * inv, my * inv, mz * inv
