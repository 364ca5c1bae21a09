"""Rough plastic: a diffuse base under a rough dielectric coating (Mitsuba 3's ``roughplastic``),
GGX or Beckmann, isotropic.

Parameters: COLOR_A diffuse reflectance, COLOR_B specular reflectance, ETA, ALPHA, DIST,
NONLINEAR, SPEC_WEIGHT (as plastic), and the coating's tables (``rough_tables``, stored in the
row by MaterialTable): ROUGH_TABLE.. its transmittance t(mu) at ROUGH_RES cosines, INTERNAL the
internal diffuse reflectance. f cos = F D G1 G1 / (4 cos wo) * ks + kd' / pi / eta^2 t(wo) t(wi) cos wi,
kd' = kd / (1 - R_int) (nonlinear: kd / (1 - kd R_int)).
"""

from __future__ import annotations

import math

import numpy as np

from ...sampling.jit import cosine_local, jit, jit_inline
from .fresnel import fresnel_dielectric
from .kinds import (ALPHA, COLOR_A, COLOR_B, DIST, ETA, INTERNAL, NONLINEAR, ROUGH_RES, ROUGH_TABLE,
                    SPEC_WEIGHT)
from .microfacet import distribution_d, sample_visible, smith_g1


@jit_inline
def _transmittance(p, mu):
    """The coating's transmittance at cosine mu, interpolated linearly (Mitsuba's lerp_gather)."""
    x = min(max(mu, 0.0), 1.0) * (ROUGH_RES - 1)
    i = min(int(x), ROUGH_RES - 2)
    w = x - i
    return (1.0 - w) * p[ROUGH_TABLE + i] + w * p[ROUGH_TABLE + i + 1]


@jit_inline
def _diffuse(p, c):
    d = p[COLOR_A + c]
    r = p[INTERNAL]
    return d / (1.0 - (d * r if p[NONLINEAR] > 0.5 else r))


@jit_inline
def eval_roughplastic(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0, 0.0, 0.0
    a, dist, eta = p[ALPHA], int(p[DIST]), p[ETA]
    hx, hy, hz = wix + wox, wiy + woy, wiz + woz
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / ln, hy / ln, hz / ln
    f = fresnel_dielectric(wox * hx + woy * hy + woz * hz, eta)[0]
    g = smith_g1(dist, a, wox, woy, woz, hx, hy, hz) * smith_g1(dist, a, wix, wiy, wiz, hx, hy, hz)
    s = f * distribution_d(dist, a, hx, hy, hz) * g / (4.0 * woz)
    t = _transmittance(p, woz) * _transmittance(p, wiz) * wiz / (math.pi * eta * eta)
    return (p[COLOR_B] * s + _diffuse(p, 0) * t, p[COLOR_B + 1] * s + _diffuse(p, 1) * t,
            p[COLOR_B + 2] * s + _diffuse(p, 2) * t)


@jit_inline
def _prob_specular(p, woz):
    t = _transmittance(p, woz)
    ps = (1.0 - t) * p[SPEC_WEIGHT]
    pd = t * (1.0 - p[SPEC_WEIGHT])
    return ps / (ps + pd) if ps + pd > 0.0 else 0.0


@jit_inline
def pdf_roughplastic(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0
    a, dist = p[ALPHA], int(p[DIST])
    hx, hy, hz = wix + wox, wiy + woy, wiz + woz
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / ln, hy / ln, hz / ln
    ps = _prob_specular(p, woz)
    spec = distribution_d(dist, a, hx, hy, hz) * smith_g1(dist, a, wox, woy, woz, hx, hy, hz) / (4.0 * woz)
    return ps * spec + (1.0 - ps) * wiz / math.pi


@jit_inline
def sample_roughplastic(p, wox, woy, woz, u0, u1, u2):
    """The specular lobe (a visible normal) with probability from the coating's transmittance and
    SPEC_WEIGHT, else cosine-weighted; weight = f cos / pdf of the mixture."""
    if woz <= 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, False
    if u0 < _prob_specular(p, woz):
        mx, my, mz = sample_visible(int(p[DIST]), p[ALPHA], wox, woy, woz, u1, u2)
        c = wox * mx + woy * my + woz * mz
        wix, wiy, wiz = 2.0 * c * mx - wox, 2.0 * c * my - woy, 2.0 * c * mz - woz
    else:
        wix, wiy, wiz = cosine_local(u1, u2)
    pdf = pdf_roughplastic(p, wix, wiy, wiz, wox, woy, woz)
    if wiz <= 0.0 or pdf <= 0.0:
        return wix, wiy, wiz, 0.0, 0.0, 0.0, 0.0, False
    r0, r1, r2 = eval_roughplastic(p, wix, wiy, wiz, wox, woy, woz)
    return wix, wiy, wiz, r0 / pdf, r1 / pdf, r2 / pdf, pdf, False


@jit
def _coating_albedo(dist, a, eta, mus, xs, ws, reflect):
    """Per cosine mu: the rough boundary's reflectance (``reflect``) or transmittance,
    sum over a Gauss-Legendre grid of visible-normal samples of F G1(wr) (or (1 - F) G1(wt))."""
    out = np.zeros(mus.shape[0])
    for k in range(mus.shape[0]):
        mu = mus[k]
        vx, vy, vz = math.sqrt(max(0.0, 1.0 - mu * mu)), 0.0, mu
        acc = 0.0
        for i in range(xs.shape[0]):
            for j in range(xs.shape[0]):
                mx, my, mz = sample_visible(dist, a, vx, vy, vz, xs[i], xs[j])
                c = vx * mx + vy * my + vz * mz
                f, cos_t, eta_it, eta_ti = fresnel_dielectric(c, eta)
                if reflect:
                    rx, ry, rz = 2.0 * c * mx - vx, 2.0 * c * my - vy, 2.0 * c * mz - vz
                    g = f * smith_g1(dist, a, rx, ry, rz, mx, my, mz)
                else:
                    s = c * eta_ti + cos_t
                    rx, ry, rz = mx * s - vx * eta_ti, my * s - vy * eta_ti, mz * s - vz * eta_ti
                    g = (1.0 - f) * smith_g1(dist, a, rx, ry, rz, mx, my, mz)
                acc += ws[i] * ws[j] * g
        out[k] = acc
    return out


def rough_tables(alpha: float, distribution: int, eta: float) -> tuple[np.ndarray, float]:
    """The coating's transmittance at ROUGH_RES cosines in [0, 1] (from outside), and its internal
    diffuse reflectance 2 mean(R_inside(mu) mu) over the same cosines, as Mitsuba 3 precomputes
    them (its quadrature: Gauss-Legendre over the visible-normal sampler's unit square)."""
    x, w = np.polynomial.legendre.leggauss(48)
    xs, ws = (x + 1) / 2, w / 2
    mus = np.maximum(1e-6, np.linspace(0.0, 1.0, ROUGH_RES))
    t = _coating_albedo(int(distribution), float(alpha), float(eta), mus, xs, ws, False)
    r_in = _coating_albedo(int(distribution), float(alpha), 1.0 / float(eta), mus, xs, ws, True)
    return t, float(np.mean(r_in * mus) * 2.0)
