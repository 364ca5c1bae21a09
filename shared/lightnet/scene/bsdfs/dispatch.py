"""The kind switch: one eval / sample / pdf over every kind, with the two-sided wrapper applied.

Scalar kernels that other kernels call (pathtrace), in the local shading frame: wo points to
the viewer, wi to the light, z is the shape's front normal. ``p`` is the material's parameter row
(kinds.py). eval returns f * |cos(wi)|; sample returns (wi, weight = f |cos| / pdf, pdf, delta).

The three entry points are compiled once each and called, not inlined: inlined, every kind's
code landed in each caller (pathtrace's scatter took minutes to compile); a call with one array
and scalars costs little beside a BSDF's arithmetic. The two-sided flip multiplies z by +-1
(exact), so each kernel is inlined once here.
"""

from __future__ import annotations

from ...sampling.jit import jit, jit_inline
from .conductor import eval_conductor, pdf_conductor, sample_conductor
from .dielectric import eval_dielectric, pdf_dielectric, sample_dielectric
from .diffuse import eval_diffuse, pdf_diffuse, sample_diffuse
from .kinds import (COLOR_A, CONDUCTOR, DIELECTRIC, DIFFUSE, MIRROR, PHONG, PLASTIC, ROUGHCONDUCTOR,
                    ROUGHDIELECTRIC, ROUGHPLASTIC)
from .phong import eval_phong, pdf_phong, sample_phong
from .plastic import eval_plastic, pdf_plastic, sample_plastic
from .roughplastic import eval_roughplastic, pdf_roughplastic, sample_roughplastic
from .roughconductor import eval_roughconductor, pdf_roughconductor, sample_roughconductor
from .roughdielectric import eval_roughdielectric, pdf_roughdielectric, sample_roughdielectric
from .twosided import flips


@jit_inline
def _eval(kind, p, wix, wiy, wiz, wox, woy, woz):
    if kind == ROUGHCONDUCTOR:
        return eval_roughconductor(p, wix, wiy, wiz, wox, woy, woz)
    if kind == PLASTIC:
        return eval_plastic(p, wix, wiy, wiz, wox, woy, woz)
    if kind == PHONG:
        return eval_phong(p, wix, wiy, wiz, wox, woy, woz)
    if kind == ROUGHPLASTIC:
        return eval_roughplastic(p, wix, wiy, wiz, wox, woy, woz)
    if kind == ROUGHDIELECTRIC:
        return eval_roughdielectric(p, wix, wiy, wiz, wox, woy, woz)
    if kind == DIFFUSE:
        return eval_diffuse(p, wix, wiy, wiz, wox, woy, woz)
    if kind == CONDUCTOR:
        return eval_conductor(p, wix, wiy, wiz, wox, woy, woz)
    return eval_dielectric(p, wix, wiy, wiz, wox, woy, woz)   # mirror, dielectric: deltas only


@jit
def bsdf_eval(kind, p, wix, wiy, wiz, wox, woy, woz):
    """f(wi, wo) * |cos(wi)| per channel (0 for delta lobes)."""
    s = -1.0 if flips(kind, p, woz) else 1.0
    return _eval(kind, p, wix, wiy, s * wiz, wox, woy, s * woz)


@jit_inline
def _pdf(kind, p, wix, wiy, wiz, wox, woy, woz):
    if kind == ROUGHCONDUCTOR:
        return pdf_roughconductor(p, wix, wiy, wiz, wox, woy, woz)
    if kind == PLASTIC:
        return pdf_plastic(p, wix, wiy, wiz, wox, woy, woz)
    if kind == PHONG:
        return pdf_phong(p, wix, wiy, wiz, wox, woy, woz)
    if kind == ROUGHPLASTIC:
        return pdf_roughplastic(p, wix, wiy, wiz, wox, woy, woz)
    if kind == ROUGHDIELECTRIC:
        return pdf_roughdielectric(p, wix, wiy, wiz, wox, woy, woz)
    if kind == DIFFUSE:
        return pdf_diffuse(p, wix, wiy, wiz, wox, woy, woz)
    if kind == CONDUCTOR:
        return pdf_conductor(p, wix, wiy, wiz, wox, woy, woz)
    return pdf_dielectric(p, wix, wiy, wiz, wox, woy, woz)


@jit
def bsdf_pdf(kind, p, wix, wiy, wiz, wox, woy, woz):
    """Solid-angle density with which ``bsdf_sample`` draws wi given wo (non-delta lobes only)."""
    s = -1.0 if flips(kind, p, woz) else 1.0
    return _pdf(kind, p, wix, wiy, s * wiz, wox, woy, s * woz)


@jit_inline
def _sample(kind, p, wox, woy, woz, u0, u1, u2):
    if kind == ROUGHCONDUCTOR:
        return sample_roughconductor(p, wox, woy, woz, u0, u1, u2)
    if kind == PLASTIC:
        return sample_plastic(p, wox, woy, woz, u0, u1, u2)
    if kind == PHONG:
        return sample_phong(p, wox, woy, woz, u0, u1, u2)
    if kind == ROUGHPLASTIC:
        return sample_roughplastic(p, wox, woy, woz, u0, u1, u2)
    if kind == ROUGHDIELECTRIC:
        return sample_roughdielectric(p, wox, woy, woz, u0, u1, u2)
    if kind == DIFFUSE:
        return sample_diffuse(p, wox, woy, woz, u0, u1, u2)
    if kind == CONDUCTOR:
        return sample_conductor(p, wox, woy, woz, u0, u1, u2)
    if kind == MIRROR:
        if woz <= 0.0:
            return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, True
        return -wox, -woy, woz, p[COLOR_A], p[COLOR_A + 1], p[COLOR_A + 2], 1.0, True
    return sample_dielectric(p, wox, woy, woz, u0, u1, u2)


@jit
def bsdf_sample(kind, p, wox, woy, woz, u0, u1, u2):
    """wi drawn for wo from uniforms u0 (lobe choice), u1, u2 (direction): (wix, wiy, wiz, weight
    r, g, b, pdf, delta). A failed sample has weight 0."""
    s = -1.0 if flips(kind, p, woz) else 1.0
    wix, wiy, wiz, r, g, b, pdf, delta = _sample(kind, p, wox, woy, s * woz, u0, u1, u2)
    return wix, wiy, s * wiz, r, g, b, pdf, delta
