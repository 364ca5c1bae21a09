"""Modified Phong (Mitsuba 0.6's ``phong``: Lafortune and Willems 1994's energy-normalized lobe
plus a Lambertian term).

Parameters: COLOR_A diffuse reflectance kd, COLOR_B specular reflectance ks, EXPONENT n,
SPEC_WEIGHT = lum(ks) / (lum(kd) + lum(ks)) (Mitsuba 0.6's sampling weight, set by MaterialTable).
f = kd / pi + ks (n + 2) / (2 pi) max(0, wi . R(wo))^n on the front side, R the mirror direction.
Mitsuba 3 has no phong: the tests check it against this definition, not against Mitsuba 3.
"""

from __future__ import annotations

import math

from ...sampling.jit import cosine_local, frame_to_world, jit_inline
from .kinds import COLOR_A, COLOR_B, EXPONENT, SPEC_WEIGHT


@jit_inline
def eval_phong(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0, 0.0, 0.0
    d = wiz / math.pi
    r0, r1, r2 = p[COLOR_A] * d, p[COLOR_A + 1] * d, p[COLOR_A + 2] * d
    c = -wix * wox - wiy * woy + wiz * woz   # wi . R(wo)
    if c > 0.0:
        n = p[EXPONENT]
        s = (n + 2.0) / (2.0 * math.pi) * math.pow(c, n) * wiz
        r0 += p[COLOR_B] * s
        r1 += p[COLOR_B + 1] * s
        r2 += p[COLOR_B + 2] * s
    return r0, r1, r2


@jit_inline
def pdf_phong(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0
    ws = p[SPEC_WEIGHT]
    c = -wix * wox - wiy * woy + wiz * woz
    spec = 0.0
    if c > 0.0:
        n = p[EXPONENT]
        spec = math.pow(c, n) * (n + 1.0) / (2.0 * math.pi)
    return ws * spec + (1.0 - ws) * wiz / math.pi


@jit_inline
def sample_phong(p, wox, woy, woz, u0, u1, u2):
    """The lobe by SPEC_WEIGHT: a power-cosine cone about R(wo) or cosine-weighted; weight = f cos / pdf
    of the mixture."""
    if woz <= 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, False
    if u0 < p[SPEC_WEIGHT]:
        ca = math.pow(u1, 1.0 / (p[EXPONENT] + 1.0))
        sa = math.sqrt(max(0.0, 1.0 - ca * ca))
        phi = 2.0 * math.pi * u2
        wix, wiy, wiz = frame_to_world(sa * math.cos(phi), sa * math.sin(phi), ca, -wox, -woy, woz)
    else:
        wix, wiy, wiz = cosine_local(u1, u2)
    pdf = pdf_phong(p, wix, wiy, wiz, wox, woy, woz)
    if wiz <= 0.0 or pdf <= 0.0:
        return wix, wiy, wiz, 0.0, 0.0, 0.0, 0.0, False
    r0, r1, r2 = eval_phong(p, wix, wiy, wiz, wox, woy, woz)
    return wix, wiy, wiz, r0 / pdf, r1 / pdf, r2 / pdf, pdf, False
