"""Affine 4x4 transforms applied to point and direction arrays."""

from __future__ import annotations

import numpy as np


def apply_point(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


def look_at(origin: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world matrix in Mitsuba's convention: local +z forward, +y up, +x to the image's left."""
    fwd = target - origin
    fwd = fwd / np.linalg.norm(fwd)
    left = np.cross(up, fwd)
    left = left / np.linalg.norm(left)
    new_up = np.cross(fwd, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, fwd, origin
    return m
