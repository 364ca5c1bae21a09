"""Shape primitives in Mitsuba 3's conventions, as world-space triangles (and analytic spheres).

rectangle: [-1,1]^2 in z=0 facing +z; disk: unit disk in z=0 facing +z; cube: [-1,1]^3 with outward normals; sphere: exact, kept
analytic because tessellated glass would bend caustics; mesh: triangles of an OBJ/PLY file (meshes.py).
"""

from __future__ import annotations

from pathlib import Path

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


def rectangle_triangles(to_world: np.ndarray) -> np.ndarray:
    return _transform_tris(_RECT, to_world)


def cube_triangles(to_world: np.ndarray) -> np.ndarray:
    return _transform_tris(_CUBE, to_world)


def disk_triangles(to_world: np.ndarray) -> np.ndarray:
    return _transform_tris(_DISK, to_world)


def _transform_tris(tris: np.ndarray, m: np.ndarray) -> np.ndarray:
    out = apply_point(m, tris.reshape(-1, 3)).reshape(-1, 3, 3)
    if np.linalg.det(m[:3, :3]) < 0:
        # A mirroring transform reverses the winding; swap to keep normals = inverse-transpose normals.
        out = out[:, [0, 2, 1]]
    return out


def mesh_triangles(path: Path, to_world: np.ndarray) -> np.ndarray:
    """Load an OBJ/PLY file as a (T,3,3) triangle array; raises ValueError with a readable reason."""
    from .meshes import load_mesh  # meshes reads materials (description); shapes stays below it

    return transform_triangles(load_mesh(path).triangles, to_world)


def transform_triangles(tris: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    """(T,3,3) object-space triangles to world space, winding kept consistent with the normals."""
    return _transform_tris(tris, to_world)


def triangle_normals(tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit geometric normals and areas; degenerate triangles get a zero normal and area."""
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(n, axis=1)
    safe = np.where(length > 0, length, 1.0)
    return n / safe[:, None], 0.5 * length
