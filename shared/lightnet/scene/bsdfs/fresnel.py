"""Fresnel equations as scalar numba kernels (Mitsuba 3's include/mitsuba/render/fresnel.h,
transcribed to float64)."""

from __future__ import annotations

import math

from ...sampling.jit import jit_inline


@jit_inline
def fresnel_dielectric(cos_i, eta):
    """Unpolarized reflectance of a dielectric boundary, interior/exterior ratio ``eta``, for a
    direction with cosine ``cos_i`` to the normal (negative: arriving from inside).

    Returns (F, cos_t, eta_it, eta_ti): cos_t is the refracted direction's cosine (sign opposite
    to cos_i), eta_it / eta_ti the relative indices across the boundary in both directions."""
    outside = cos_i >= 0.0
    eta_it = eta if outside else 1.0 / eta
    eta_ti = 1.0 / eta if outside else eta
    cos_t2 = 1.0 - (1.0 - cos_i * cos_i) * eta_ti * eta_ti
    ci = abs(cos_i)
    ct = math.sqrt(max(cos_t2, 0.0))
    if eta == 1.0:
        r = 0.0
    elif ci == 0.0 or cos_t2 <= 0.0:
        r = 1.0
    else:
        a_s = (ci - eta_it * ct) / (ci + eta_it * ct)
        a_p = (ct - eta_it * ci) / (ct + eta_it * ci)
        r = 0.5 * (a_s * a_s + a_p * a_p)
    if cos_t2 <= 0.0:
        r = 1.0
    cos_t = -ct if cos_i >= 0.0 else ct
    return r, cos_t, eta_it, eta_ti


@jit_inline
def fresnel_conductor(cos_i, eta, k):
    """Unpolarized reflectance of a conductor of complex index eta + i k (one channel), exact
    (Mitsuba's ``fresnel_conductor``, after K.D. Moeller, Optics, 1988)."""
    c2 = cos_i * cos_i
    s2 = 1.0 - c2
    s4 = s2 * s2
    t1 = eta * eta - k * k - s2
    a2pb2 = math.sqrt(max(t1 * t1 + 4.0 * k * k * eta * eta, 0.0))
    a = math.sqrt(max(0.5 * (a2pb2 + t1), 0.0))
    term1 = a2pb2 + c2
    term2 = 2.0 * cos_i * a
    r_s = (term1 - term2) / (term1 + term2)
    term3 = a2pb2 * c2 + s4
    term4 = term2 * s2
    r_p = r_s * (term3 - term4) / (term3 + term4)
    return 0.5 * (r_s + r_p)


@jit_inline
def fresnel_diffuse_reflectance(eta):
    """Hemispherical average of the dielectric reflectance (Mitsuba's fits: Egan and Hilgeman 1973
    below eta 1, d'Eon and Irving 2011 above)."""
    if eta < 1.0:
        return 0.0636 / eta + eta * (eta * -1.4399 + 0.7099) + 0.6681
    i1 = 1.0 / eta
    i2 = i1 * i1
    i3 = i2 * i1
    i4 = i3 * i1
    i5 = i4 * i1
    return 0.919317 - 3.4793 * i1 + 6.75335 * i2 - 7.80989 * i3 + 4.98554 * i4 - 1.36881 * i5
