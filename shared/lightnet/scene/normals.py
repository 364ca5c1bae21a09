"""Shading normals: per-triangle corner normals (T,3,3), from a mesh file or computed smooth.

A mesh shades with normals interpolated over each triangle from its three corners where its file
gives vertex normals (OBJ ``vn``, PLY ``nx ny nz``, a Mitsuba .serialized mesh's normals), or
where the scene asks for smooth normals of a mesh without them (Mitsuba XML's default,
``face_normals`` false; the scene YAML's ``face_normals: false``). Smooth normals are computed as
Mitsuba 3 computes them (Mesh::recompute_vertex_normals): each face's unit normal added to its
corners weighted by the corner's angle, then normalised; vertices are the file's (an OBJ's corner
is its position index with its uv index, as Mitsuba's OBJ reader keys vertices), so a uv seam
stays a crease.

At a hit the shading normal is the corner normals blended by the point's barycentrics,
normalised, on the side of the request's (geometric) normal: ``shading_normals_at``. The request's
``normal`` stays geometric (ray offsets, which side a surface is met from); the guards against
light leaking through the geometric surface are the ops' (docs/materials.md).
"""

from __future__ import annotations

import numpy as np


def smooth_vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V,3) unit vertex normals: the angle-weighted sum of the adjacent faces' unit normals
    (Mitsuba 3's rule); a vertex only on degenerate faces gets (0, 0, 1)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p = v[f]                                                   # (T,3,3)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    out = np.zeros_like(v)
    for i in range(3):  # three corners, each over all faces at once
        d0 = p[:, (i + 1) % 3] - p[:, i]
        d1 = p[:, (i + 2) % 3] - p[:, i]
        l0 = np.linalg.norm(d0, axis=1)
        l1 = np.linalg.norm(d1, axis=1)
        ok = (l0 > 0) & (l1 > 0)
        c = np.where(ok, (d0 * d1).sum(1) / np.where(ok, l0 * l1, 1.0), 1.0)
        angle = np.arccos(np.clip(c, -1.0, 1.0))
        np.add.at(out, f[:, i], n * angle[:, None])
    ln = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.divide(out, ln, out=np.zeros_like(out), where=ln > 0)
    out[ln[:, 0] == 0] = (0.0, 0.0, 1.0)
    return out


def smooth_corner_normals(vertices: np.ndarray, faces: np.ndarray,
                          uv_index: np.ndarray | None = None) -> np.ndarray:
    """(T,3,3) smooth corner normals of a mesh; ``uv_index`` (T,3), where given, splits a vertex
    whose corners name different uvs (Mitsuba's OBJ vertices)."""
    f = np.asarray(faces, dtype=np.int64)
    if uv_index is not None and len(uv_index) == len(f):
        key = f * (int(np.max(uv_index, initial=-1)) + 2) + (np.asarray(uv_index, dtype=np.int64) + 1)
        uniq, inv = np.unique(key.ravel(), return_inverse=True)
        first = np.zeros(len(uniq), dtype=np.int64)
        first[inv] = f.ravel()                       # each split vertex's position index
        verts = np.asarray(vertices, dtype=np.float64)[first]
        f = inv.reshape(f.shape)
        return smooth_vertex_normals(verts, f)[f]
    return smooth_vertex_normals(vertices, f)[f]


def file_corner_normals(normals: np.ndarray, normal_index: np.ndarray) -> np.ndarray | None:
    """(T,3,3) unit corner normals from a file's normals and per-corner indices; None where some
    corner names none (-1) or a normal is zero or not finite (such a mesh shades flat)."""
    idx = np.asarray(normal_index, dtype=np.int64)
    nr = np.asarray(normals, dtype=np.float64)
    if not len(nr) or not len(idx) or (idx < 0).any() or idx.max() >= len(nr):
        return None
    c = nr[idx]
    ln = np.linalg.norm(c, axis=2, keepdims=True)
    if not np.isfinite(c).all() or (ln == 0).any():
        return None
    return c / ln


def transform_corner_normals(corners: np.ndarray, to_world: np.ndarray, flip: bool = False) -> np.ndarray:
    """Object-space corner normals to world space by the inverse transpose of ``to_world``'s
    linear part, normalised; ``flip``: reversed (flip_normals), corners reordered [0, 2, 1] as
    the triangles' are."""
    m = np.asarray(to_world, dtype=np.float64)[:3, :3]
    it = np.linalg.inv(m).T
    w = np.asarray(corners, dtype=np.float64) @ it.T
    ln = np.linalg.norm(w, axis=2, keepdims=True)
    w = np.divide(w, ln, out=np.zeros_like(w), where=ln > 0)
    if flip:
        w = -w[:, [0, 2, 1]]
    return w


def barycentrics(triangles: np.ndarray, prim: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(b1, b2) of points ``position`` on triangles ``triangles[prim]`` (p = p0 + b1 e1 + b2 e2);
    0 on degenerate triangles."""
    p0 = triangles[prim, 0]
    e1, e2 = triangles[prim, 1] - p0, triangles[prim, 2] - p0
    v = np.asarray(position, dtype=np.float64) - p0
    d00, d01, d11 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d20, d21 = (v * e1).sum(1), (v * e2).sum(1)
    den = d00 * d11 - d01 * d01
    safe = np.where(den != 0.0, den, 1.0)
    b1 = np.where(den != 0.0, (d11 * d20 - d01 * d21) / safe, 0.0)
    b2 = np.where(den != 0.0, (d00 * d21 - d01 * d20) / safe, 0.0)
    return b1, b2


def shading_normals_at(triangles: np.ndarray, corners: np.ndarray, prim: np.ndarray, position: np.ndarray,
                       side: np.ndarray) -> np.ndarray:
    """(n,3) shading normals at hits ``position`` on triangles ``prim``: the corner normals blended
    by barycentrics, normalised, flipped into the hemisphere of ``side`` (the request's geometric
    normal). Rows with prim < 0 (spheres) or a degenerate blend take ``side`` itself."""
    side = np.asarray(side, dtype=np.float64)
    out = side.copy()
    prim = np.asarray(prim)
    rows = np.nonzero(prim >= 0)[0]
    if not len(rows):
        return out
    tri = prim[rows]
    b1, b2 = barycentrics(triangles, tri, np.asarray(position)[rows])
    c = corners[tri].astype(np.float64)
    n = c[:, 0] + b1[:, None] * (c[:, 1] - c[:, 0]) + b2[:, None] * (c[:, 2] - c[:, 0])
    ln = np.linalg.norm(n, axis=1)
    good = ln > 1e-12
    n = np.where(good[:, None], n / np.where(good, ln, 1.0)[:, None], side[rows])
    flip = (n * side[rows]).sum(1) < 0.0
    n[flip] = -n[flip]
    out[rows] = n
    return out
