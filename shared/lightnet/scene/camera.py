"""Perspective camera in Mitsuba's convention (local +z forward, +x to the image's left, +y up)."""

from __future__ import annotations

import math

import numpy as np

from ..sampling.jit import jit, jit_inline
from .description import CameraDesc


@jit_inline
def film_direction(px, py, width, height, tan_x, tan_y, m):
    """The unit ray direction through film position (px, py) (pixels, continuous; x right, y down
    from the top-left); m is the camera's to_world rotation (3x3). Every camera ray is made here."""
    lx = (1.0 - 2.0 * px / width) * tan_x
    ly = (1.0 - 2.0 * py / height) * tan_y
    dx = m[0, 0] * lx + m[0, 1] * ly + m[0, 2]
    dy = m[1, 0] * lx + m[1, 1] * ly + m[1, 2]
    dz = m[2, 0] * lx + m[2, 1] * ly + m[2, 2]
    inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
    return dx * inv, dy * inv, dz * inv


@jit
def _film_directions(px, py, width, height, tan_x, tan_y, m, d):
    for i in range(px.shape[0]):
        d[i, 0], d[i, 1], d[i, 2] = film_direction(px[i], py[i], width, height, tan_x, tan_y, m)


class Camera:
    def __init__(self, desc: CameraDesc):
        self.width, self.height = desc.width, desc.height
        self.to_world = desc.to_world
        aspect = self.width / self.height
        axis = desc.fov_axis
        if axis == "smaller":
            axis = "x" if self.width <= self.height else "y"
        elif axis == "larger":
            axis = "x" if self.width > self.height else "y"
        t = math.tan(math.radians(desc.fov) / 2)
        self.tan_x, self.tan_y = (t, t / aspect) if axis == "x" else (t * aspect, t)
        self.origin = desc.to_world[:3, 3].copy()
        self.filter = desc.filter          # the reconstruction filter (render/filters.py samples it)
        self.near_clip, self.far_clip = desc.near_clip, desc.far_clip

    def clip_range(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(t_near, t_far) of primary rays with unit directions ``d``, as Mitsuba's perspective
        sensor: the clip distances are measured along the camera's axis (local +z), so a ray at
        angle theta to it starts at near_clip / cos(theta). None where the camera has no clipping."""
        if self.near_clip is None and self.far_clip is None:
            return None
        axis = self.to_world[:3, 2] / np.linalg.norm(self.to_world[:3, 2])
        inv_cos = 1.0 / (d @ axis)
        near = (self.near_clip or 0.0) * inv_cos
        far = np.full(len(d), np.inf) if self.far_clip is None else self.far_clip * inv_cos
        return near, far

    def generate_rays(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays (origins, unit directions) through film positions px, py (``film_direction``)."""
        px = np.ascontiguousarray(px, dtype=np.float64)
        d = np.empty((len(px), 3))
        _film_directions(px, np.ascontiguousarray(py, dtype=np.float64), self.width, self.height, self.tan_x,
                         self.tan_y, np.ascontiguousarray(self.to_world[:3, :3], dtype=np.float64), d)
        return np.broadcast_to(self.origin, d.shape).copy(), d
