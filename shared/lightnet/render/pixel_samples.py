"""Stratified jittered pixel samples from counter-based streams keyed by (seed, pixel, sample).

spp samples fill a gx x gy grid of strata (gx = ceil(sqrt(spp))), jittered inside each stratum;
when spp is not gx*gy a per-pixel random toroidal shift (Cranley-Patterson) keeps every sample
uniform over the pixel, so the estimate stays unbiased for any spp.
"""

from __future__ import annotations

import math

import numpy as np

from ..sampling.rng import uniform

DIM_JITTER_X, DIM_JITTER_Y, DIM_SHIFT_X, DIM_SHIFT_Y = 0, 1, 2, 3


def pixel_offsets(key: np.uint64, pixel: np.ndarray, spp: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Film offsets in [0,1)^2 for every (pixel, sample): arrays of shape (len(pixel) * spp,) and sample ids."""
    s = np.tile(np.arange(spp, dtype=np.uint64), len(pixel))
    pix = np.repeat(pixel.astype(np.uint64), spp)
    sample_id = pix * np.uint64(spp) + s
    gx = math.ceil(math.sqrt(spp))
    gy = math.ceil(spp / gx)
    cx = (s % np.uint64(gx)).astype(np.float64)
    cy = (s // np.uint64(gx)).astype(np.float64)
    jx = uniform(key, sample_id, DIM_JITTER_X)
    jy = uniform(key, sample_id, DIM_JITTER_Y)
    ox, oy = (cx + jx) / gx, (cy + jy) / gy
    if gx * gy != spp:
        ox = (ox + uniform(key, pix, DIM_SHIFT_X)) % 1.0
        oy = (oy + uniform(key, pix, DIM_SHIFT_Y)) % 1.0
    return ox, oy, sample_id
