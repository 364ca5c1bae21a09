"""Mesh files as world-space triangles with the materials their files name.

OBJ goes through lightnet's own parser (obj_loader: negative indices, n-gons, usemtl/MTL read
right); PLY through trimesh, whose PLY reader has no such trap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import limits
from .checks import MAX_MAGNITUDE
from .description import MaterialDesc
from .obj_loader import MtlMaterial, read_mtl, read_mtllibs, read_obj
from .normals import file_corner_normals, smooth_corner_normals
from .serialized import read_serialized_mesh


@dataclass
class LoadedMesh:
    """Triangles (T,3,3) before to_world; ``tri_group`` indexes ``groups`` (one entry per material
    the file names, None where no usemtl applies)."""

    triangles: np.ndarray
    tri_group: np.ndarray
    groups: list[MtlMaterial | None]
    warnings: list[str] = field(default_factory=list)
    # (T,3,2) texture coordinates per corner, v flipped as Mitsuba's OBJ reader does (row 0 of an
    # image at v' = 0); None where the file gives none for some face (textures need them).
    tri_uv: np.ndarray | None = None
    # The file gives vertex normals (OBJ vn, PLY nx ny nz, serialized normals).
    has_normals: bool = False
    # (T,3,3) object-space unit corner normals for shading (scene/normals.py): the file's, or
    # smooth ones computed where ``load_mesh`` was asked to; None: the mesh shades flat.
    tri_normals: np.ndarray | None = None


def load_mesh(path: Path, shape_index: int | None = None, normals: str = "file") -> LoadedMesh:
    """Read an OBJ, PLY or Mitsuba .serialized file (mesh ``shape_index`` of it); raises
    ValueError with a readable reason. ``normals``: "file" (the file's vertex normals where it
    has them), "smooth" (those, else computed as Mitsuba does: scene/normals.py) or "face"."""
    suffix = path.suffix.lower()
    if suffix == ".obj":
        mesh = _load_obj(path, normals)
    elif suffix == ".serialized":
        tris, uv, nrm, faces, verts = read_serialized_mesh(path, shape_index or 0, limits.limit(limits.MESH_BYTES),
                                                           with_normals=True)
        corners = None
        if normals != "face":
            corners = file_corner_normals(nrm, faces) if nrm is not None else None
            if corners is None and normals == "smooth":
                corners = smooth_corner_normals(verts, faces)
        mesh = LoadedMesh(tris, np.zeros(len(tris), dtype=np.int64), [None], tri_uv=uv,
                          has_normals=nrm is not None, tri_normals=corners)
    else:
        mesh = _load_ply(path, normals)
    # One vertex at 1e300 would make the scene's size (and every length relative to it) infinite.
    if len(mesh.triangles) and np.abs(mesh.triangles).max() > MAX_MAGNITUDE:
        raise ValueError(f"mesh has a vertex coordinate of magnitude above {MAX_MAGNITUDE:g}")
    return mesh


def mesh_companions(path: Path) -> list[Path]:
    """Files a mesh file reads besides itself: an OBJ's MTL libraries (those that exist beside it)."""
    if path.suffix.lower() != ".obj":
        return []
    # streamed a chunk at a time (an uploaded OBJ is not read whole again); names as read_obj gives them
    names = read_mtllibs(path, limits.limit(limits.MESH_BYTES))
    return [p for p in (_library(path, n) for n in names) if p is not None]


def _library(obj: Path, name: str) -> Path | None:
    """The material library ``name`` an OBJ names, when it exists in the OBJ's folder (or below)."""
    p = (obj.parent / name).resolve()
    return p if p.is_relative_to(obj.parent.resolve()) and p.is_file() else None


def _load_obj(path: Path, normals: str = "file") -> LoadedMesh:
    m = read_obj(path, max_bytes=limits.limit(limits.MESH_BYTES))
    warnings = [f"{path.name}: {w}" for w in m.warnings]
    library: dict[str, MtlMaterial] = {}
    for lib in m.mtllibs:
        p = _library(path, lib)
        if p is None:
            warnings.append(f"{path.name}: material library {lib!r} not found next to it; its materials are grey diffuse")
            continue
        library.update(_mtl_textures(read_mtl(p), p, path))
    groups: list[MtlMaterial | None] = []
    missing = []
    for name in m.material_names:
        mat = library.get(name)
        if mat is None and library:
            missing.append(name)
        groups.append(mat)
    if missing:
        warnings.append(f"{path.name}: usemtl {', '.join(repr(n) for n in missing[:5])} not in its MTL files; grey diffuse")
    approx = [f"{g.name!r} ({g.approximated})" for g in groups if g is not None and g.approximated]
    if approx:
        warnings.append(f"{path.name}: materials approximated: {'; '.join(approx[:6])}"
                        + (f" and {len(approx) - 6} more" if len(approx) > 6 else ""))
    tri_group = m.face_material.astype(np.int64)
    if (tri_group < 0).any():
        groups.append(None)
        tri_group = np.where(tri_group < 0, len(groups) - 1, tri_group)
    tri_uv = None
    if len(m.uvs) and len(m.uv_index) and (m.uv_index >= 0).all():
        tri_uv = np.array(m.uvs[m.uv_index][..., :2], dtype=np.float64)
        tri_uv[..., 1] = 1.0 - tri_uv[..., 1]
    corners = None
    if normals != "face":
        corners = file_corner_normals(m.normals, m.normal_index) if len(m.normals) else None
        if corners is None and len(m.normals):
            warnings.append(f"{path.name}: vertex normals (vn) missing on some faces (or zero): "
                            + ("smooth normals computed instead" if normals == "smooth" else "the mesh shades flat"))
        if corners is None and normals == "smooth":
            corners = smooth_corner_normals(m.vertices, m.faces, m.uv_index if len(m.uvs) else None)
    return LoadedMesh(m.triangles(), tri_group, groups, warnings, tri_uv, has_normals=len(m.normals) > 0,
                      tri_normals=corners)


def _load_ply(path: Path, normals: str = "file") -> LoadedMesh:
    import trimesh  # imported lazily: loading it costs ~0.3 s and only PLY scenes need it

    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise ValueError(f"cannot read mesh: {exc}") from None
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    verts = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(faces) == 0:
        raise ValueError("mesh has no triangles")
    if not np.isfinite(verts).all():
        raise ValueError("mesh has NaN or infinite vertices")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise ValueError(f"face vertex indices must be in [0, {len(verts)}), got min {faces.min()} max {faces.max()}")
    corners, has = None, _ply_has_normals(path)
    if normals != "face":
        if has:   # trimesh keeps the file's normals in its cache (computing them only where absent)
            vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
            corners = file_corner_normals(vn, faces) if len(vn) == len(verts) else None
        if corners is None and normals == "smooth":
            corners = smooth_corner_normals(verts, faces)
    return LoadedMesh(verts[faces], np.zeros(len(faces), dtype=np.int64), [None], has_normals=has,
                      tri_normals=corners)


def _ply_has_normals(path: Path) -> bool:
    """Whether a PLY's vertex element declares nx, ny, nz (read from its header only)."""
    with open(path, "rb") as f:
        head = f.read(64 << 10)
    end = head.find(b"end_header")
    lines = head[:end if end >= 0 else len(head)].split(b"\n")
    props, in_vertex = set(), False
    for ln in lines:
        w = ln.split()
        if len(w) >= 2 and w[0] == b"element":
            in_vertex = w[1] == b"vertex"
        elif in_vertex and len(w) >= 3 and w[0] == b"property":
            props.add(w[-1])
    return {b"nx", b"ny", b"nz"} <= props


def _mtl_textures(mats: dict[str, MtlMaterial], mtl: Path, obj: Path) -> dict[str, MtlMaterial]:
    """A diffuse or phong material's ``map_Kd`` drawn as its (diffuse) reflectance (scene/textures.py), as Mitsuba's
    OBJ importer does, where the image is beside the OBJ (or below) and reads: ``map_kd_file``.
    Otherwise its Kd stays, said in the material's note."""
    from .textures import IMAGE_SUFFIXES, load_image

    for m in mats.values():
        if m.kind not in ("diffuse", "phong") or not m.map_kd:
            continue
        f = (mtl.parent / m.map_kd).resolve()
        if not (f.is_relative_to(obj.parent.resolve()) and f.suffix.lower() in IMAGE_SUFFIXES and f.is_file()):
            continue
        try:
            load_image(f, True)
        except ValueError:
            continue
        m.map_kd_file = f
        note = f"texture {m.map_kd} not drawn (its Kd {m.kd.tolist()} is used)"
        rest = [n for n in (m.approximated or "").split("; ") if n and n != note]
        m.approximated = "; ".join(rest) or None
    return mats


def mtl_textures(path: Path) -> list[Path]:
    """The texture files an OBJ's MTL libraries draw (for the scene's dependencies)."""
    out = []
    for lib in mesh_companions(path):
        for m in _mtl_textures(read_mtl(lib), lib, path).values():
            f = getattr(m, "map_kd_file", None)
            if f is not None:
                out.append(f)
    return out


def mtl_material_desc(key: str, m: MtlMaterial) -> MaterialDesc:
    """The scene material an MTL material stands for (see read_mtl for the mapping)."""
    if m.kind == "mirror":
        return MaterialDesc(key, "mirror", reflectance=np.ones(3), twosided=True)
    if m.kind == "dielectric":
        return MaterialDesc(key, "dielectric", reflectance=np.ones(3), ior=m.ior, twosided=True)
    tex = getattr(m, "map_kd_file", None)   # map_Kd, drawn (_mtl_textures)
    if m.kind == "phong":  # Ks and Ns, as Mitsuba 0.6's OBJ importer maps them (obj_loader.read_mtl)
        out = MaterialDesc(key, "phong", reflectance=m.kd, specular_reflectance=m.ks, exponent=m.ns)
        if tex is not None:
            from .textures import TextureDesc
            out.reflectance_texture = TextureDesc("bitmap", tex)
        return out
    if tex is not None:
        from .textures import TextureDesc
        return MaterialDesc(key, "diffuse", reflectance=np.clip(m.kd, 0.0, 1.0),
                            reflectance_texture=TextureDesc("bitmap", tex))
    return MaterialDesc(key, "diffuse", reflectance=np.clip(m.kd, 0.0, 1.0))
