"""Specular scattering (mirror, glass) shared by camera paths, path tracing and photon tracing."""

from __future__ import annotations

import numpy as np

from ..sampling.warp import dot, fresnel_dielectric, reflect
from .materials import DIELECTRIC


def scatter_specular(kind: np.ndarray, albedo: np.ndarray, ior: np.ndarray, d: np.ndarray, ng: np.ndarray,
                     u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New directions and throughput weights at mirror or glass hits.

    d: incoming ray directions (unit, pointing at the surface); ng: front-side normals.
    Glass picks reflection with probability F (Russian roulette on the Fresnel term), so the weight
    stays 1 and one path is followed instead of a tree.
    """
    cos_d = dot(d, ng)
    entering = cos_d < 0
    n = np.where(entering[:, None], ng, -ng)
    out = reflect(d, n)
    weight = albedo.copy()
    glass = kind == DIELECTRIC
    if glass.any():
        eta = np.where(entering[glass], ior[glass], 1.0 / ior[glass])
        cos_i = np.abs(cos_d[glass])
        f, cos_t = fresnel_dielectric(cos_i, eta)
        refract = u[glass] >= f
        dg, ng_g = d[glass], n[glass]
        t_dir = dg / eta[:, None] + (cos_i / eta - cos_t)[:, None] * ng_g
        t_dir /= np.linalg.norm(t_dir, axis=1, keepdims=True)
        sel = np.where(refract[:, None], t_dir, out[glass])
        out[glass] = sel
        weight[glass] = 1.0
    return out, weight
