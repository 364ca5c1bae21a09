"""Shape primitives in Mitsuba 3's conventions, as world-space triangles (and analytic spheres).

rectangle: [-1,1]^2 in z=0 facing +z; disk: unit disk in z=0 facing +z; cube: [-1,1]^3 with outward normals; sphere: exact, kept
analytic because tessellated glass would bend caustics; mesh: triangles of an OBJ/PLY file (meshes.py).
"""

from __future__ import annotations

import numpy as np

from .transform import apply_point

_RECT = np.array([[[-1, -1, 0], [1, -1, 0], [1, 1, 0]],
                  [[-1, -1, 0], [1, 1, 0], [-1, 1, 0]]], dtype=np.float64)


def _cube_triangles() -> np.ndarray:
    tris = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            # Build the face in its own frame so the winding gives an outward normal.
            u, v = (axis + 1) % 3, (axis + 2) % 3
            corners = []
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign, a * sign, b
                corners.append(p)
            c = np.array(corners)
            tris.append([c[0], c[1], c[2]])
            tris.append([c[0], c[2], c[3]])
    return np.array(tris)


_CUBE = _cube_triangles()

# Mitsuba's disk: the unit disk in z=0 facing +z, here as a fan of 256 triangles (area within
# 0.01 % of pi; an emitting disk's power is that of the fan, which is what is drawn).
_DISK_SEGMENTS = 256
_phi = np.linspace(0.0, 2 * np.pi, _DISK_SEGMENTS + 1)
_ring = np.stack([np.cos(_phi), np.sin(_phi), np.zeros_like(_phi)], axis=1)
_DISK = np.stack([np.zeros((_DISK_SEGMENTS, 3)), _ring[:-1], _ring[1:]], axis=1)


# Object-space triangles of the built-in shape types (a mesh brings its own).
TEMPLATES = {"rectangle": _RECT, "cube": _CUBE, "disk": _DISK}


def transform_triangles(tris: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    """(T,3,3) object-space triangles to world space, winding kept consistent with the normals."""
    out = apply_point(to_world, tris.reshape(-1, 3)).reshape(-1, 3, 3)
    if np.linalg.det(to_world[:3, :3]) < 0:
        # A mirroring transform reverses the winding; swap to keep normals = inverse-transpose normals.
        out = out[:, [0, 2, 1]]
    return out


def triangle_normals(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit geometric normals and areas; degenerate triangles get a zero normal and area."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(n, axis=1)
    safe = np.where(length > 0, length, 1.0)
    return n / safe[:, None], 0.5 * length
