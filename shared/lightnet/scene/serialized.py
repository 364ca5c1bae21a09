"""Mitsuba's ``.serialized`` mesh container: zlib-compressed meshes with a table of offsets at the end.

Layout (Mitsuba 0.6 and 3, format versions 3 and 4): per mesh a uint16 0x041C tag, a uint16
version, then a zlib stream holding uint32 flags, (v4) a NUL-terminated name, uint64 vertex and
triangle counts, positions, optional normals, uvs and colours, then the index triples. The file
ends with one offset per mesh (uint64 in v4, uint32 in v3) and a uint32 mesh count. Everything
is read within the mesh-size limit: counts that do not fit the file's bytes are an error, not an
allocation.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

_TAG = 0x041C
_NORMALS, _UVS, _COLORS, _FACE_NORMALS, _SINGLE, _DOUBLE = 0x1, 0x2, 0x8, 0x10, 0x1000, 0x2000


def read_serialized(path: Path, shape_index: int, max_bytes: int) -> np.ndarray:
    """The triangles (T,3,3) of mesh ``shape_index`` in ``path``; ValueError with a reason."""
    return read_serialized_mesh(path, shape_index, max_bytes)[0]


def read_serialized_mesh(path: Path, shape_index: int, max_bytes: int, with_normals: bool = False) -> tuple:
    """The triangles (T,3,3) of mesh ``shape_index`` and their corner uvs (T,3,2), None where the
    mesh stores none (textures: scene/textures.py); ValueError with a reason. ``with_normals``:
    also its vertex normals (V,3) (None where it stores none, or asks for face normals), faces
    (T,3) and vertices (V,3), for shading normals (scene/normals.py)."""
    size = path.stat().st_size
    if size > max_bytes:
        raise ValueError(f"above the {max_bytes} byte limit for meshes")
    with open(path, "rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) < 8 or struct.unpack_from("<H", data, 0)[0] != _TAG:
        raise ValueError("not a Mitsuba .serialized file (no 0x041C tag)")
    version = struct.unpack_from("<H", data, 2)[0]
    if version not in (3, 4):
        raise ValueError(f"serialized format version {version} (3 and 4 are read)")
    count = struct.unpack_from("<I", data, len(data) - 4)[0]
    width = 8 if version == 4 else 4
    table = len(data) - 4 - width * count
    if count == 0 or table < 0:
        raise ValueError(f"the mesh table at the end of the file is broken ({count} meshes)")
    if not 0 <= shape_index < count:
        raise ValueError(f"shape_index {shape_index} out of range: the file holds {count} meshes")
    offsets = np.frombuffer(data, dtype="<u8" if width == 8 else "<u4", count=count, offset=table).astype(np.int64)
    start = int(offsets[shape_index])
    end = int(offsets[shape_index + 1]) if shape_index + 1 < count else table
    if not 0 <= start < end <= len(data) or struct.unpack_from("<H", data, start)[0] != _TAG:
        raise ValueError(f"mesh {shape_index}: bad offset {start} in the mesh table")
    out = _mesh(data[start + 4:end], version, max_bytes, shape_index)
    return out if with_normals else out[:2]


def _mesh(blob: bytes, version: int, max_bytes: int, index: int) -> tuple[np.ndarray, np.ndarray | None]:
    d = zlib.decompressobj()
    try:
        head = d.decompress(blob, 4096)
    except zlib.error as exc:
        raise ValueError(f"mesh {index}: corrupt zlib data ({exc})") from None
    flags = struct.unpack_from("<I", head, 0)[0]
    pos = 4
    if version == 4:
        nul = head.find(b"\0", pos)
        if nul < 0:
            raise ValueError(f"mesh {index}: name not terminated")
        pos = nul + 1
    if len(head) < pos + 16:
        raise ValueError(f"mesh {index}: truncated header")
    nv, nt = struct.unpack_from("<QQ", head, pos)
    pos += 16
    real = 8 if flags & _DOUBLE else 4
    per_vertex = 3 * real + (3 * real if flags & _NORMALS else 0) + (2 * real if flags & _UVS else 0) \
        + (3 * real if flags & _COLORS else 0)
    index_bytes = 8 if nv > 0xFFFFFFFF else 4
    need = pos + nv * per_vertex + nt * 3 * index_bytes
    if nt == 0 or nv < 3:
        raise ValueError(f"mesh {index}: no triangles")
    if need > max_bytes:
        raise ValueError(f"mesh {index}: claims {nv} vertices and {nt} triangles, above the mesh-size limit")
    try:
        body = head + d.decompress(d.unconsumed_tail, need - len(head))
    except zlib.error as exc:
        raise ValueError(f"mesh {index}: corrupt zlib data ({exc})") from None
    if len(body) < need:
        raise ValueError(f"mesh {index}: truncated ({len(body)} of {need} bytes)")
    rt = "<f8" if real == 8 else "<f4"
    verts = np.frombuffer(body, dtype=rt, count=3 * nv, offset=pos).reshape(-1, 3).astype(np.float64)
    faces_at = pos + nv * per_vertex
    faces = np.frombuffer(body, dtype="<u8" if index_bytes == 8 else "<u4", count=3 * nt,
                          offset=faces_at).reshape(-1, 3).astype(np.int64)
    if faces.max() >= nv:
        raise ValueError(f"mesh {index}: a face index is past the {nv} vertices")
    if not np.isfinite(verts).all():
        raise ValueError(f"mesh {index}: NaN or infinite vertices")
    uv = None
    if flags & _UVS:   # after the positions and the normals, as stored (no flip, as Mitsuba reads them)
        uv_at = pos + nv * 3 * real * (2 if flags & _NORMALS else 1)
        uvs = np.frombuffer(body, dtype=rt, count=2 * nv, offset=uv_at).reshape(-1, 2).astype(np.float64)
        uv = uvs[faces] if np.isfinite(uvs).all() else None
    nrm = None
    if flags & _NORMALS and not flags & _FACE_NORMALS:  # right after the positions
        nrm = np.frombuffer(body, dtype=rt, count=3 * nv, offset=pos + nv * 3 * real).reshape(-1, 3).astype(np.float64)
    return verts[faces], uv, nrm, faces, verts
