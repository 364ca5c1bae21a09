"""Warps from uniform numbers to directions, and local frames, vectorized over arrays."""

from __future__ import annotations

import numpy as np

from .jit import cosine_local, frame_to_world, jit, sphere_dir, tangents


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


@jit
def _frames(n, t, s):
    for i in range(n.shape[0]):
        t[i, 0], t[i, 1], t[i, 2], s[i, 0], s[i, 1], s[i, 2] = tangents(n[i, 0], n[i, 1], n[i, 2])


@jit
def _to_world(local, n, out):
    for i in range(n.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = frame_to_world(local[i, 0], local[i, 1], local[i, 2], n[i, 0], n[i, 1], n[i, 2])


@jit
def _cosine_local(u1, u2, out):
    for i in range(u1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = cosine_local(u1[i], u2[i])


@jit
def _sphere_dir(u1, u2, out):
    for i in range(u1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = sphere_dir(u1[i], u2[i])


def frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two tangents completing unit normals n (m, 3) to orthonormal frames (``jit.tangents``)."""
    n = np.ascontiguousarray(n, dtype=np.float64)
    t, s = np.empty_like(n), np.empty_like(n)
    _frames(n, t, s)
    return t, s


def to_world(local: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Local directions (m, 3) in the frames of unit normals n (m, 3), to world."""
    n = np.ascontiguousarray(n, dtype=np.float64)
    out = np.empty_like(n)
    _to_world(np.ascontiguousarray(local, dtype=np.float64), n, out)
    return out


def uniform_sphere(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Unit directions (m, 3) uniform over the sphere (``jit.sphere_dir``)."""
    u1 = np.ascontiguousarray(u1, dtype=np.float64)
    out = np.empty((len(u1), 3))
    _sphere_dir(u1, np.ascontiguousarray(u2, dtype=np.float64), out)
    return out


def cosine_hemisphere(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Local directions (m, 3) with pdf cos(theta)/pi (``jit.cosine_local``)."""
    u1 = np.ascontiguousarray(u1, dtype=np.float64)
    out = np.empty((len(u1), 3))
    _cosine_local(u1, np.ascontiguousarray(u2, dtype=np.float64), out)
    return out

