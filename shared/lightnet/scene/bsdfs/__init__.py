"""The BSDF library: one module per BSDF (eval, sample, pdf as scalar numba kernels in the local
shading frame, float64), the kind switch (``dispatch``), and this registry with array facades.

Conventions (docs/materials.md): z is the shape's front normal; ``wo`` points to the viewer,
``wi`` to the light; eval gives f(wi, wo) |cos wi|; sample draws wi for wo and returns its weight
f |cos| / pdf; delta lobes (smooth conductor, dielectric, plastic's coating) have eval and pdf 0
and are returned by sample with ``delta`` set. A material's parameters are one float64 row
(``kinds``: slots COLOR_A, ALPHA, ETA, ...), built by ``parameter_row``.
"""

from __future__ import annotations

import numpy as np

from ...sampling.jit import jit
from . import kinds
from .conductors import CONDUCTORS, conductor_ior
from .dispatch import bsdf_eval, bsdf_pdf, bsdf_sample
from .kinds import CODES, DISTRIBUTIONS, NAMES, N_PARAMS

__all__ = ["CODES", "CONDUCTORS", "DISTRIBUTIONS", "NAMES", "N_PARAMS", "conductor_ior", "evaluate", "kinds",
           "parameter_row", "pdf", "sample"]

_LUMINANCE = np.array([0.212671, 0.715160, 0.072169])  # Rec. 709 Y, Mitsuba 0.6's getLuminance


def parameter_row(kind: str, *, reflectance=0.5, specular_reflectance=1.0, specular_transmittance=1.0,
                  eta=(0.0, 0.0, 0.0), k=(1.0, 1.0, 1.0), alpha: float = 0.1, distribution: str = "ggx",
                  ior: float = 1.5, exponent: float = 30.0, nonlinear: bool = False,
                  twosided: bool = False) -> np.ndarray:
    """The float64 parameter row of one material of ``kind`` (kinds.NAMES), the derived sampling
    weights included. Colours are a number or three; ``reflectance`` is the diffuse one."""
    rgb = lambda v: np.broadcast_to(np.asarray(v, dtype=np.float64), 3)  # noqa: E731
    p = np.zeros(N_PARAMS)
    code = CODES[kind]
    if code in (kinds.CONDUCTOR, kinds.ROUGHCONDUCTOR):
        p[0:3], p[3:6], p[6:9] = rgb(specular_reflectance), rgb(eta), rgb(k)
    elif code in (kinds.DIELECTRIC, kinds.ROUGHDIELECTRIC):
        p[0:3], p[3:6] = rgb(specular_reflectance), rgb(specular_transmittance)
    else:
        p[0:3], p[3:6] = rgb(reflectance), rgb(specular_reflectance)
    p[kinds.ALPHA] = alpha
    p[kinds.DIST] = DISTRIBUTIONS[distribution]
    p[kinds.ETA] = ior
    p[kinds.EXPONENT] = exponent
    p[kinds.NONLINEAR] = float(nonlinear)
    p[kinds.TWOSIDED] = float(twosided)
    if code == kinds.ROUGHPLASTIC:
        from .roughplastic import rough_tables
        table, internal = rough_tables(alpha, DISTRIBUTIONS[distribution], ior)
        p[kinds.ROUGH_TABLE:kinds.ROUGH_TABLE + kinds.ROUGH_RES] = table
        p[kinds.INTERNAL] = internal
    if code in (kinds.PLASTIC, kinds.ROUGHPLASTIC):   # Mitsuba 3: means of the two reflectances
        d, s = p[0:3].mean(), p[3:6].mean()
        p[kinds.SPEC_WEIGHT] = s / (d + s) if d + s > 0 else 0.0
    elif code == kinds.PHONG:      # Mitsuba 0.6: luminances
        d, s = float(_LUMINANCE @ p[0:3]), float(_LUMINANCE @ p[3:6])
        p[kinds.SPEC_WEIGHT] = s / (d + s) if d + s > 0 else 0.0
    return p


@jit
def _eval_rows(kind, p, wi, wo, out):
    for i in range(wi.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = bsdf_eval(kind, p, wi[i, 0], wi[i, 1], wi[i, 2],
                                                    wo[i, 0], wo[i, 1], wo[i, 2])


@jit
def _pdf_rows(kind, p, wi, wo, out):
    for i in range(wi.shape[0]):
        out[i] = bsdf_pdf(kind, p, wi[i, 0], wi[i, 1], wi[i, 2], wo[i, 0], wo[i, 1], wo[i, 2])


@jit
def _sample_rows(kind, p, wo, u, wi, weight, pdf_out, delta):
    for i in range(wo.shape[0]):
        (wi[i, 0], wi[i, 1], wi[i, 2], weight[i, 0], weight[i, 1], weight[i, 2], pdf_out[i],
         delta[i]) = bsdf_sample(kind, p, wo[i, 0], wo[i, 1], wo[i, 2], u[i, 0], u[i, 1], u[i, 2])


def _dirs(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, 3))


def evaluate(kind: int, params: np.ndarray, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """f(wi, wo) |cos wi| (n, 3) for n direction pairs, local frame."""
    wi, wo = _dirs(wi), _dirs(wo)
    out = np.empty((len(wi), 3))
    _eval_rows(int(kind), np.ascontiguousarray(params, dtype=np.float64), wi, wo, out)
    return out


def pdf(kind: int, params: np.ndarray, wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The solid-angle density (n,) of sampling wi given wo."""
    wi, wo = _dirs(wi), _dirs(wo)
    out = np.empty(len(wi))
    _pdf_rows(int(kind), np.ascontiguousarray(params, dtype=np.float64), wi, wo, out)
    return out


def sample(kind: int, params: np.ndarray, wo: np.ndarray, u: np.ndarray):
    """Directions wi drawn for wo from uniforms u (n, 3): (wi (n,3), weight (n,3), pdf (n,), delta (n,))."""
    wo = _dirs(wo)
    u = np.ascontiguousarray(np.asarray(u, dtype=np.float64).reshape(-1, 3))
    n = len(wo)
    wi, weight, p, delta = np.empty((n, 3)), np.empty((n, 3)), np.empty(n), np.empty(n, np.bool_)
    _sample_rows(int(kind), np.ascontiguousarray(params, dtype=np.float64), wo, u, wi, weight, p, delta)
    return wi, weight, p, delta
