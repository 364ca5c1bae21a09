"""Perspective camera in Mitsuba's convention (local +z forward, +x to the image's left, +y up)."""

from __future__ import annotations

import math

import numpy as np

from .description import CameraDesc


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

    def generate_rays(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays through film positions (pixels, continuous; x right, y down from the top-left)."""
        x = (1.0 - 2.0 * px / self.width) * self.tan_x
        y = (1.0 - 2.0 * py / self.height) * self.tan_y
        local = np.stack([x, y, np.ones_like(x)], axis=-1)
        d = local @ self.to_world[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.origin, d.shape).copy(), d
