"""Jitted primary rays of a tile, with stratified pixel samples keyed by (seed, pixel, sample).

spp samples fill a gx x gy grid of strata (gx = ceil(sqrt(spp))), jittered inside each stratum;
when spp is not gx*gy a per-pixel random toroidal shift (Cranley-Patterson) keeps every sample
uniform over the pixel, so the estimate stays unbiased for any spp. tests/helpers/oracles.py
``pixel_offsets`` is the numpy reference ``camera_rays`` is tested against.

The renderer's numpy glue was about 28 % of a gi.yaml render (measured); this kernel and the
segment kernel of lighting/chains.py fuse it.
"""

from __future__ import annotations

import numpy as np

from ..sampling.jit import jit, stream_base, uniform_at
from ..scene.camera import film_direction
from .filters import filter_offset

# Dimensions of a camera sample's random stream (the renderer's Fresnel choices start past them);
# the shift is drawn from the pixel's stream, the jitter from the sample's.
DIM_JITTER_X, DIM_JITTER_Y, DIM_SHIFT_X, DIM_SHIFT_Y = 0, 1, 2, 3


@jit
def camera_rays(key, x0, y0, w, h, width, height, spp, s0, s1, gx, gy, shift, tan_x, tan_y, m, origin, o, d, sid,
                f_kind, f_radius, f_values, f_cumulative):
    """Rays for samples s0 <= s < s1 (of spp) in each pixel of the tile [x0, x0+w) x [y0, y0+h),
    row-major, samples inner. The stratified offset in [0, 1)^2 goes through the reconstruction
    filter's inverse CDF (render/filters.py; the box leaves it as it is)."""
    r = 0
    for yy in range(h):
        for xx in range(w):
            x, y = x0 + xx, y0 + yy
            pix = np.uint64(y * width + x)
            sx, sy = 0.0, 0.0
            if shift:
                pb = stream_base(key, pix)
                sx, sy = uniform_at(pb, DIM_SHIFT_X), uniform_at(pb, DIM_SHIFT_Y)
            for s in range(s0, s1):
                idx = pix * np.uint64(spp) + np.uint64(s)
                b = stream_base(key, idx)
                ox = ((s % gx) + uniform_at(b, DIM_JITTER_X)) / gx
                oy = ((s // gx) + uniform_at(b, DIM_JITTER_Y)) / gy
                if shift:
                    ox = (ox + sx) % 1.0
                    oy = (oy + sy) % 1.0
                ox = filter_offset(ox, f_kind, f_radius, f_values, f_cumulative)
                oy = filter_offset(oy, f_kind, f_radius, f_values, f_cumulative)
                d[r, 0], d[r, 1], d[r, 2] = film_direction(x + ox, y + oy, width, height, tan_x, tan_y, m)
                o[r, 0], o[r, 1], o[r, 2] = origin[0], origin[1], origin[2]
                sid[r] = idx
                r += 1
