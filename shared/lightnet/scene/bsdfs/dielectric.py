"""Smooth dielectric boundary: Fresnel reflection and Snell refraction (Mitsuba's ``dielectric``).

Parameters: ETA interior / exterior, COLOR_A specular reflectance, COLOR_B specular
transmittance. Both lobes are deltas: eval and pdf are 0; sample picks reflection with
probability F. Refraction scales radiance by (eta_t / eta_i)^-2 as Mitsuba does in radiance
mode (lightnet's own ``dielectric`` code path, ``scene/bsdf_kernels.py``, does not: a path that
leaves the glass again has the factor cancel).
"""

from __future__ import annotations

from ...sampling.jit import jit_inline
from .fresnel import fresnel_dielectric
from .kinds import COLOR_A, COLOR_B, ETA


@jit_inline
def eval_dielectric(p, wix, wiy, wiz, wox, woy, woz):
    return 0.0, 0.0, 0.0


@jit_inline
def pdf_dielectric(p, wix, wiy, wiz, wox, woy, woz):
    return 0.0


@jit_inline
def sample_dielectric(p, wox, woy, woz, u0, u1, u2):
    """Reflect with probability F (weight: specular reflectance), else refract (weight:
    transmittance * eta_ti^2); returns pdf F or 1 - F."""
    f, cos_t, eta_it, eta_ti = fresnel_dielectric(woz, p[ETA])
    if u0 <= f:
        return -wox, -woy, woz, p[COLOR_A], p[COLOR_A + 1], p[COLOR_A + 2], f, True
    s = eta_ti * eta_ti
    return (-eta_ti * wox, -eta_ti * woy, cos_t, p[COLOR_B] * s, p[COLOR_B + 1] * s, p[COLOR_B + 2] * s,
            1.0 - f, True)
