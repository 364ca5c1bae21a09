"""Smooth conductor: a mirror whose reflectance follows the conductor Fresnel equations with angle
(Mitsuba's ``conductor``).

Parameters: COLOR_A specular reflectance (a factor), COLOR_B eta, COLOR_C k (per channel, RGB;
named metals: bsdfs/conductors.py). A delta lobe: eval and pdf are 0, sample reflects.
"""

from __future__ import annotations

from ...sampling.jit import jit_inline
from .fresnel import fresnel_conductor
from .kinds import COLOR_A, COLOR_B, COLOR_C


@jit_inline
def conductor_fresnel(p, cos_i):
    """Reflectance per channel at cosine cos_i, the specular reflectance factor included."""
    return (p[COLOR_A] * fresnel_conductor(cos_i, p[COLOR_B], p[COLOR_C]),
            p[COLOR_A + 1] * fresnel_conductor(cos_i, p[COLOR_B + 1], p[COLOR_C + 1]),
            p[COLOR_A + 2] * fresnel_conductor(cos_i, p[COLOR_B + 2], p[COLOR_C + 2]))


@jit_inline
def eval_conductor(p, wix, wiy, wiz, wox, woy, woz):
    return 0.0, 0.0, 0.0


@jit_inline
def pdf_conductor(p, wix, wiy, wiz, wox, woy, woz):
    return 0.0


@jit_inline
def sample_conductor(p, wox, woy, woz, u0, u1, u2):
    """Mirror reflection; weight = F(cos) * specular reflectance, pdf 1 (discrete)."""
    if woz <= 0.0:
        return 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, True
    f0, f1, f2 = conductor_fresnel(p, woz)
    return -wox, -woy, woz, f0, f1, f2, 1.0, True
