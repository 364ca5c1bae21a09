"""Smooth plastic: a diffuse base under a smooth dielectric coating (Mitsuba's ``plastic``), with
internal scattering between the two accounted for in closed form.

Parameters: COLOR_A diffuse reflectance, COLOR_B specular reflectance, ETA interior / exterior,
NONLINEAR, SPEC_WEIGHT = mean(specular) / (mean(diffuse) + mean(specular)) (Mitsuba's sampling
weight; set by MaterialTable). The specular lobe is a delta: eval and pdf cover the diffuse lobe,
sample returns delta=True when it picked the specular one.
"""

from __future__ import annotations

import math

from ...sampling.jit import cosine_local, jit_inline
from .fresnel import fresnel_diffuse_reflectance, fresnel_dielectric
from .kinds import COLOR_A, COLOR_B, ETA, NONLINEAR, SPEC_WEIGHT


@jit_inline
def _diffuse_scale(p, c):
    """Channel c of the diffuse reflectance divided by the internal reflection series."""
    d = p[COLOR_A + c]
    fdr = fresnel_diffuse_reflectance(1.0 / p[ETA])
    return d / (1.0 - (d * fdr if p[NONLINEAR] > 0.5 else fdr))


@jit_inline
def _prob_specular(p, f_o):
    ps = f_o * p[SPEC_WEIGHT]
    pd = (1.0 - f_o) * (1.0 - p[SPEC_WEIGHT])
    return ps / (ps + pd) if ps + pd > 0.0 else 0.0


@jit_inline
def eval_plastic(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0, 0.0, 0.0
    eta = p[ETA]
    f_o = fresnel_dielectric(woz, eta)[0]
    f_i = fresnel_dielectric(wiz, eta)[0]
    s = wiz / (math.pi * eta * eta) * (1.0 - f_o) * (1.0 - f_i)
    return _diffuse_scale(p, 0) * s, _diffuse_scale(p, 1) * s, _diffuse_scale(p, 2) * s


@jit_inline
def pdf_plastic(p, wix, wiy, wiz, wox, woy, woz):
    if wiz <= 0.0 or woz <= 0.0:
        return 0.0
    f_o = fresnel_dielectric(woz, p[ETA])[0]
    return (1.0 - _prob_specular(p, f_o)) * wiz / math.pi


@jit_inline
def sample_plastic(p, wox, woy, woz, u0, u1, u2):
    if woz <= 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, False
    eta = p[ETA]
    f_o = fresnel_dielectric(woz, eta)[0]
    ps = _prob_specular(p, f_o)
    if u0 < ps:
        w = f_o / ps
        return -wox, -woy, woz, p[COLOR_B] * w, p[COLOR_B + 1] * w, p[COLOR_B + 2] * w, ps, True
    x, y, z = cosine_local(u1, u2)
    if z <= 0.0:
        return x, y, z, 0.0, 0.0, 0.0, 0.0, False
    f_i = fresnel_dielectric(z, eta)[0]
    w = (1.0 - f_o) * (1.0 - f_i) / (eta * eta * (1.0 - ps))
    return (x, y, z, _diffuse_scale(p, 0) * w, _diffuse_scale(p, 1) * w, _diffuse_scale(p, 2) * w,
            (1.0 - ps) * z / math.pi, False)
