"""Warps from uniform numbers to directions, and local frames, vectorized over arrays."""

from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def normalize(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two tangents completing unit normals n to orthonormal frames (Duff et al. 2017, branchless)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    s = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, s


def to_world(local: np.ndarray, n: np.ndarray) -> np.ndarray:
    t, s = frame(n)
    return t * local[:, :1] + s * local[:, 1:2] + n * local[:, 2:3]


def cosine_hemisphere(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Local directions with pdf cos(theta)/pi."""
    r = np.sqrt(u1)
    phi = 2 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - u1))], axis=1)


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    return d - 2 * dot(d, n)[:, None] * n


def fresnel_dielectric(cos_i: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpolarized Fresnel reflectance and cos of the refracted angle; cos_i > 0, eta = n_t / n_i."""
    sin2_t = (1 - cos_i ** 2) / eta ** 2
    tir = sin2_t >= 1
    cos_t = np.sqrt(np.maximum(0.0, 1 - sin2_t))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    f = np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))
    return f, cos_t
