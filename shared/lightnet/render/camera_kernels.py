"""Jitted camera work of a tile: primary rays with stratified pixel samples, and sorting camera hits.

The renderer's numpy glue was about 28 % of a gi.yaml render (measured); these kernels fuse it.
Random numbers are the same as pixel_samples.pixel_offsets draws (same keys and dimensions).
"""

from __future__ import annotations

import math

import numpy as np

from ..sampling.jit import jit, stream_base, uniform_at
from ..scene.materials import DIFFUSE
from .pixel_samples import DIM_JITTER_X, DIM_JITTER_Y, DIM_SHIFT_X, DIM_SHIFT_Y



@jit
def camera_rays(key, x0, y0, w, h, width, height, spp, s0, s1, gx, gy, shift, tan_x, tan_y, m, origin, o, d, sid):
    """Rays for samples s0 <= s < s1 (of spp) in each pixel of the tile [x0, x0+w) x [y0, y0+h),
    row-major, samples inner."""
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
                lx = (1.0 - 2.0 * (x + ox) / width) * tan_x
                ly = (1.0 - 2.0 * (y + oy) / height) * tan_y
                dx = m[0, 0] * lx + m[0, 1] * ly + m[0, 2]
                dy = m[1, 0] * lx + m[1, 1] * ly + m[1, 2]
                dz = m[2, 0] * lx + m[2, 1] * ly + m[2, 2]
                inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
                d[r, 0], d[r, 1], d[r, 2] = dx * inv, dy * inv, dz * inv
                o[r, 0], o[r, 1], o[r, 2] = origin[0], origin[1], origin[2]
                sid[r] = idx
                r += 1


@jit
def sort_camera_hits(hit, shape, ng, material, d, beta, row, shape_radiance, kind_tab, twosided_tab,
                     radiance, is_request, normal, is_specular):
    """Add emission seen along the rays; flag diffuse hits (requests, normal toward the camera side)
    and specular hits (continue). One-sided diffuse surfaces seen from behind are black."""
    for i in range(hit.shape[0]):
        is_request[i] = False
        is_specular[i] = False
        if not hit[i]:
            continue
        gx, gy, gz = ng[i, 0], ng[i, 1], ng[i, 2]
        front = -(gx * d[i, 0] + gy * d[i, 1] + gz * d[i, 2]) > 0.0
        s = shape[i]
        r = row[i]
        if front:
            radiance[r, 0] += beta[i, 0] * shape_radiance[s, 0]
            radiance[r, 1] += beta[i, 1] * shape_radiance[s, 1]
            radiance[r, 2] += beta[i, 2] * shape_radiance[s, 2]
        mt = material[i]
        if kind_tab[mt] == DIFFUSE:
            if front or twosided_tab[mt]:
                is_request[i] = True
                sgn = 1.0 if front else -1.0
                normal[i, 0], normal[i, 1], normal[i, 2] = sgn * gx, sgn * gy, sgn * gz
        else:
            is_specular[i] = True
