"""Lambertian reflection: f = R / pi on the front side.

Parameters: COLOR_A reflectance. (lightnet's ops draw diffuse surfaces by their own code paths;
this kernel is the same BSDF for the library's tests and for a future op that mixes lobes.)
"""

from __future__ import annotations

import math

from ...sampling.jit import cosine_local, jit_inline
from .kinds import COLOR_A


@jit_inline
def eval_diffuse(p, wix, wiy, wiz, wox, woy, woz):
    """f * cos(wi)."""
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0, 0.0, 0.0
    c = wiz / math.pi
    return p[COLOR_A] * c, p[COLOR_A + 1] * c, p[COLOR_A + 2] * c


@jit_inline
def pdf_diffuse(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0
    return wiz / math.pi


@jit_inline
def sample_diffuse(p, wox, woy, woz, u0, u1, u2):
    """Cosine-weighted: weight = R."""
    if woz <= 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, False
    x, y, z = cosine_local(u1, u2)
    if z <= 0.0:
        return x, y, z, 0.0, 0.0, 0.0, 0.0, False
    return x, y, z, p[COLOR_A], p[COLOR_A + 1], p[COLOR_A + 2], z / math.pi, False
