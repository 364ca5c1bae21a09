"""Rough conductor: Torrance-Sparrow microfacets (GGX or Beckmann, isotropic) with conductor
Fresnel, sampled by visible normals (Mitsuba's ``roughconductor``).

Parameters: COLOR_A specular reflectance, COLOR_B eta, COLOR_C k, ALPHA roughness, DIST.
f cos(wi) = F(wo.h) D(h) G1(wo) G1(wi) / (4 cos(wo)).
"""

from __future__ import annotations

import math

from ...sampling.jit import jit_inline
from .conductor import conductor_fresnel
from .kinds import ALPHA, DIST
from .microfacet import distribution_d, sample_visible, smith_g1


@jit_inline
def _half(wix, wiy, wiz, wox, woy, woz):
    hx, hy, hz = wix + wox, wiy + woy, wiz + woz
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    if ln == 0.0:
        return 0.0, 0.0, 1.0
    return hx / ln, hy / ln, hz / ln


@jit_inline
def eval_roughconductor(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0, 0.0, 0.0
    a, dist = p[ALPHA], int(p[DIST])
    hx, hy, hz = _half(wix, wiy, wiz, wox, woy, woz)
    d = distribution_d(dist, a, hx, hy, hz)
    g = smith_g1(dist, a, wox, woy, woz, hx, hy, hz) * smith_g1(dist, a, wix, wiy, wiz, hx, hy, hz)
    s = d * g / (4.0 * woz)
    f0, f1, f2 = conductor_fresnel(p, wox * hx + woy * hy + woz * hz)
    return f0 * s, f1 * s, f2 * s


@jit_inline
def pdf_roughconductor(p, wix, wiy, wiz, wox, woy, woz):
    """Visible-normal density D_wo(h) times the reflection Jacobian 1 / (4 wo.h)."""
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0
    a, dist = p[ALPHA], int(p[DIST])
    hx, hy, hz = _half(wix, wiy, wiz, wox, woy, woz)
    return distribution_d(dist, a, hx, hy, hz) * smith_g1(dist, a, wox, woy, woz, hx, hy, hz) / (4.0 * woz)


@jit_inline
def sample_roughconductor(p, wox, woy, woz, u0, u1, u2):
    """wi = wo reflected about a visible normal; weight = F G1(wi)."""
    if woz <= 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, False
    a, dist = p[ALPHA], int(p[DIST])
    mx, my, mz = sample_visible(dist, a, wox, woy, woz, u1, u2)
    c = wox * mx + woy * my + woz * mz
    wix, wiy, wiz = 2.0 * c * mx - wox, 2.0 * c * my - woy, 2.0 * c * mz - woz
    if wiz <= 0.0 or c <= 0.0:
        return wix, wiy, wiz, 0.0, 0.0, 0.0, 0.0, False
    pdf = distribution_d(dist, a, mx, my, mz) * smith_g1(dist, a, wox, woy, woz, mx, my, mz) / (4.0 * woz)
    g = smith_g1(dist, a, wix, wiy, wiz, mx, my, mz)
    f0, f1, f2 = conductor_fresnel(p, c)
    return wix, wiy, wiz, f0 * g, f1 * g, f2 * g, pdf, False
