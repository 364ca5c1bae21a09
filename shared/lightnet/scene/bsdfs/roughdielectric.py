"""Rough dielectric boundary: microfacet reflection and refraction (Walter et al. 2007, as
Mitsuba's ``roughdielectric``), GGX or Beckmann, visible-normal sampling.

Parameters: ETA interior / exterior, ALPHA, DIST, COLOR_A specular reflectance, COLOR_B specular
transmittance. wo points to the viewer, wi to the light; either may be below the surface (inside).
Refraction scales radiance by eta_ti^2 (Mitsuba's radiance mode).
"""

from __future__ import annotations

import math

from ...sampling.jit import jit_inline
from .fresnel import fresnel_dielectric
from .kinds import ALPHA, COLOR_A, COLOR_B, DIST, ETA
from .microfacet import distribution_d, sample_visible, smith_g1, visible_pdf


@jit_inline
def _generalized_half(eta_, reflect, wix, wiy, wiz, wox, woy, woz):
    """The microfacet normal that maps wo to wi, on the upper side."""
    s = 1.0 if reflect else eta_
    hx, hy, hz = wox + wix * s, woy + wiy * s, woz + wiz * s
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    if ln == 0.0:
        return 0.0, 0.0, 0.0
    if hz < 0.0:
        ln = -ln
    return hx / ln, hy / ln, hz / ln


@jit_inline
def eval_roughdielectric(p, wix, wiy, wiz, wox, woy, woz):
    if woz == 0.0 or wiz == 0.0:
        return 0.0, 0.0, 0.0
    eta = p[ETA]
    a, dist = p[ALPHA], int(p[DIST])
    reflect = woz * wiz > 0.0
    eta_ = eta if woz > 0.0 else 1.0 / eta
    hx, hy, hz = _generalized_half(eta_, reflect, wix, wiy, wiz, wox, woy, woz)
    d = distribution_d(dist, a, hx, hy, hz)
    if d == 0.0:
        return 0.0, 0.0, 0.0
    dwo = wox * hx + woy * hy + woz * hz
    dwi = wix * hx + wiy * hy + wiz * hz
    f = fresnel_dielectric(dwo, eta)[0]
    g = smith_g1(dist, a, wox, woy, woz, hx, hy, hz) * smith_g1(dist, a, wix, wiy, wiz, hx, hy, hz)
    if reflect:
        v = f * d * g / (4.0 * abs(woz))
        return p[COLOR_A] * v, p[COLOR_A + 1] * v, p[COLOR_A + 2] * v
    denom = dwo + eta_ * dwi
    # Radiance mode: (1/eta_)^2 times eta_^2 from the Jacobian leaves no eta_ factor.
    v = abs((1.0 - f) * d * g * dwo * dwi / (woz * denom * denom))
    return p[COLOR_B] * v, p[COLOR_B + 1] * v, p[COLOR_B + 2] * v


@jit_inline
def pdf_roughdielectric(p, wix, wiy, wiz, wox, woy, woz):
    if woz == 0.0 or wiz == 0.0:
        return 0.0
    eta = p[ETA]
    a, dist = p[ALPHA], int(p[DIST])
    reflect = woz * wiz > 0.0
    eta_ = eta if woz > 0.0 else 1.0 / eta
    hx, hy, hz = _generalized_half(eta_, reflect, wix, wiy, wiz, wox, woy, woz)
    dwo = wox * hx + woy * hy + woz * hz
    dwi = wix * hx + wiy * hy + wiz * hz
    if dwo * woz <= 0.0 or dwi * wiz <= 0.0:
        return 0.0
    f = fresnel_dielectric(dwo, eta)[0]
    s = 1.0 if woz > 0.0 else -1.0
    pm = visible_pdf(dist, a, s * wox, s * woy, s * woz, hx, hy, hz)
    if reflect:
        return f * pm / (4.0 * abs(dwi))
    denom = dwo + eta_ * dwi
    return (1.0 - f) * pm * abs(eta_ * eta_ * dwi / (denom * denom))


@jit_inline
def sample_roughdielectric(p, wox, woy, woz, u0, u1, u2):
    """A visible normal m, then reflection with probability F(wo.m) else refraction; weight G1(wi, m)
    times the lobe's colour (and eta_ti^2 through the boundary)."""
    if woz == 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, False
    eta = p[ETA]
    a, dist = p[ALPHA], int(p[DIST])
    s = 1.0 if woz > 0.0 else -1.0
    mx, my, mz = sample_visible(dist, a, s * wox, s * woy, s * woz, u1, u2)
    pm = visible_pdf(dist, a, s * wox, s * woy, s * woz, mx, my, mz)
    dwo = wox * mx + woy * my + woz * mz
    f, cos_t, eta_it, eta_ti = fresnel_dielectric(dwo, eta)
    if u0 <= f:
        wix, wiy, wiz = 2.0 * dwo * mx - wox, 2.0 * dwo * my - woy, 2.0 * dwo * mz - woz
        dwi = wix * mx + wiy * my + wiz * mz
        if wiz * woz <= 0.0 or dwi == 0.0:
            return wix, wiy, wiz, 0.0, 0.0, 0.0, 0.0, False
        g = smith_g1(dist, a, wix, wiy, wiz, mx, my, mz)
        pdf = f * pm / (4.0 * abs(dwi))
        return wix, wiy, wiz, p[COLOR_A] * g, p[COLOR_A + 1] * g, p[COLOR_A + 2] * g, pdf, False
    c = dwo * eta_ti + cos_t
    wix, wiy, wiz = mx * c - wox * eta_ti, my * c - woy * eta_ti, mz * c - woz * eta_ti
    dwi = wix * mx + wiy * my + wiz * mz
    if wiz * woz >= 0.0:
        return wix, wiy, wiz, 0.0, 0.0, 0.0, 0.0, False
    denom = dwo + eta_it * dwi
    pdf = (1.0 - f) * pm * abs(eta_it * eta_it * dwi / (denom * denom))
    g = smith_g1(dist, a, wix, wiy, wiz, mx, my, mz) * eta_ti * eta_ti
    return wix, wiy, wiz, p[COLOR_B] * g, p[COLOR_B + 1] * g, p[COLOR_B + 2] * g, pdf, False
