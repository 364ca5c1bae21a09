"""A loaded scene: camera, material table, ray tracer and emitters, ready for rendering."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np

from ..documents import cut
from ..errors import ValidationError
from ..geometry import RayTracer
from ..sampling.jit import jit
from .bsdf_kernels import leave_surface
from .camera import Camera
from .description import SceneDesc, load_scene_file
from .environment import build_environment
from .lights import DIRECTIONAL, POINT, SPOT, AreaLights, PointLights
from .materials import DIFFUSE, MaterialTable
from .meshes import load_mesh, mtl_material_desc
from .normals import barycentrics, shading_normals_at, transform_corner_normals
from .shapes import TEMPLATES, transform_triangles, triangle_normals
from .transform import apply_point

log = logging.getLogger("lightnet.scene")


class Scene:
    """Everything the renderer and LightOps need; immutable after construction and shared by threads."""

    def __init__(self, desc: SceneDesc, source: str | None = None):
        # Mesh files load first: an OBJ's usemtl groups become shapes of their own (with the MTL's
        # materials) before the material table and shape arrays are built.
        self.warnings: list[str] = list(desc.warnings)  # what was approximated, said once each
        mesh_uv: dict = {}   # each mesh shape's (T,3,2) corner uvs, or None (textures: scene/textures.py)
        mesh_nrm: dict = {}  # each mesh shape's (T,3,3) object-space corner normals, or None (scene/normals.py)
        desc, meshes = _load_meshes(desc, source, self.warnings, mesh_uv, mesh_nrm)
        desc = _mean_where_no_uv(desc, mesh_uv, self.warnings)
        self.desc = desc
        self.camera = Camera(desc.camera)
        mats = list(desc.materials.values())
        self.materials = MaterialTable(mats)
        n_shapes = len(desc.shapes)
        self.shape_names = [s.name for s in desc.shapes]
        self.shape_material = np.array([self.materials.index(s.material) for s in desc.shapes], dtype=np.int32)
        self.shape_radiance = np.zeros((n_shapes, 3))
        tris, tri_shape, sph_c, sph_r, sph_s, tri_uv, tri_sn = [], [], [], [], [], [], []
        for i, s in enumerate(desc.shapes):
            if s.radiance is not None:
                self.shape_radiance[i] = s.radiance
            if s.type in TEMPLATES:
                t = transform_triangles(TEMPLATES[s.type], s.to_world)
                tri_uv.append(template_uv(s.type))
            elif s.type == "mesh":
                t = transform_triangles(meshes.pop(i), s.to_world)  # each object-space copy freed as used
                tri_uv.append(mesh_uv.get(i))
                c = mesh_nrm.get(i)
                tri_sn.append(None if c is None else transform_corner_normals(c, s.to_world, s.flip_normals))
            else:
                scale = float(np.cbrt(abs(np.linalg.det(s.to_world[:3, :3]))))
                sph_c.append(apply_point(s.to_world, s.center[None])[0])
                sph_r.append(s.radius * scale)
                sph_s.append(i)
                continue
            if s.flip_normals:  # reversed winding: the geometric normal (and an emitter's side) flips
                t = t[:, [0, 2, 1]]
            tris.append(t)
            if len(tri_sn) < len(tris):  # a built-in shape: flat
                tri_sn.append(None)
            tri_shape.append(np.full(len(t), i, dtype=np.int32))
        self.triangles = np.concatenate(tris) if tris else np.zeros((0, 3, 3))
        self.tri_shape = np.concatenate(tri_shape) if tri_shape else np.zeros(0, dtype=np.int32)
        self.tri_normal, self.tri_area = triangle_normals(self.triangles)
        self.tri_uv = _texture_coordinates(self, desc, tris, tri_uv, sph_s, source)
        # (T,3,3) float32 unit corner normals where some mesh shades smooth, else None (then requests
        # never carry shading_normal and every op shades with the geometric normal, bit for bit).
        self.tri_shading = _shading_corners(tris, tri_sn, self.tri_normal)
        _say_flat_kinds(self, desc, tri_sn)
        self.sphere_center = np.array(sph_c).reshape(-1, 3)
        self.sphere_radius = np.array(sph_r, dtype=np.float64)
        self.sphere_shape = np.array(sph_s, dtype=np.int32)
        self.tracer = RayTracer(self.triangles, self.tri_shape, self.tri_normal,
                                self.sphere_center, self.sphere_radius, self.sphere_shape, self.shape_material)
        self.shape_emissive = self.shape_radiance.max(axis=1) > 0
        pts = [self.triangles.reshape(-1, 3)]
        if len(self.sphere_radius):
            pts += [self.sphere_center - self.sphere_radius[:, None], self.sphere_center + self.sphere_radius[:, None]]
        allp = np.concatenate(pts) if sum(len(p) for p in pts) else np.zeros((1, 3))
        self.bbox = np.array([allp.min(axis=0), allp.max(axis=0)])
        extent = float(np.linalg.norm(self.bbox[1] - self.bbox[0])) or 1.0
        self.extent = extent
        # One ray offset for the whole scene, proportional to its size and to its largest coordinate
        # (float32 precision, in which Embree traces, is relative to that): the same image at any unit.
        self.eps = 1e-5 * max(extent, float(np.abs(self.bbox).max()), 1e-3)
        _check_emitter_areas(self, source)
        et = self.shape_emissive[self.tri_shape] & (self.tri_area > 0)
        es = self.shape_emissive[self.sphere_shape] if len(self.sphere_shape) else np.zeros(0, dtype=bool)
        self.area_lights = AreaLights(
            self.triangles[et], self.shape_radiance[self.tri_shape[et]], self.tri_normal[et], self.tri_area[et],
            self.sphere_center[es], self.sphere_radius[es], self.shape_radiance[self.sphere_shape[es]])
        pl = desc.point_lights
        env = getattr(desc, "environment", None)
        self.environment = build_environment(env)
        kinds = {"point": POINT, "spot": SPOT, "directional": DIRECTIONAL}
        self.point_lights = PointLights(
            np.array([p.position for p in pl]).reshape(-1, 3), np.array([p.intensity for p in pl]).reshape(-1, 3),
            np.array([kinds[p.kind] for p in pl], np.int64),
            np.array([p.direction if p.direction is not None else np.zeros(3) for p in pl]).reshape(-1, 3),
            np.array([p.cutoff_angle for p in pl]), np.array([p.beam_width for p in pl]),
            ((self.bbox[0] + self.bbox[1]) / 2, max(0.5 * extent, 1e-6)))

    @property
    def has_textures(self) -> bool:
        """Whether some surface draws a texture: then requests carry ``uv`` (docs/materials.md)."""
        return self.tri_uv is not None

    def surface_uv(self, prim: np.ndarray, position: np.ndarray) -> np.ndarray:
        """(n, 2) texture coordinates at hit points ``position`` on triangles ``prim``: the corner
        uvs blended by the point's barycentrics (0 where prim is -1: spheres, misses)."""
        n = len(prim)
        out = np.zeros((n, 2))
        rows = np.nonzero(np.asarray(prim) >= 0)[0]
        if self.tri_uv is None or not len(rows):
            return out
        tri = prim[rows]
        b1, b2 = barycentrics(self.triangles, tri, np.asarray(position, dtype=np.float64)[rows])
        uv = self.tri_uv[tri]
        out[rows] = uv[:, 0] + b1[:, None] * (uv[:, 1] - uv[:, 0]) + b2[:, None] * (uv[:, 2] - uv[:, 0])
        return out

    @property
    def has_shading_normals(self) -> bool:
        """Whether some mesh shades with interpolated normals: then requests carry ``shading_normal``."""
        return self.tri_shading is not None

    def shading_normals_at(self, prim: np.ndarray, position: np.ndarray, side: np.ndarray) -> np.ndarray:
        """(n, 3) shading normals at hits ``position`` on triangles ``prim`` (-1: a sphere, which
        takes ``side``), on the side of ``side``, the hits' geometric normals (scene/normals.py)."""
        if self.tri_shading is None:
            return np.array(side, dtype=np.float64)
        return shading_normals_at(self.triangles, self.tri_shading, prim, position, side)

    def offset(self, p: np.ndarray, ng: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray origins p (m, 3) pushed off the surface to the side the new directions d leave to
        (``bsdf_kernels.leave_surface``, as the jitted kernels do it)."""
        out = np.empty((len(p), 3))
        _leave_surfaces(*(np.ascontiguousarray(a, dtype=np.float64) for a in (p, ng, d)), self.eps, out)
        return out


@jit
def _leave_surfaces(p, ng, d, eps, out):
    for i in range(p.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = leave_surface(p[i, 0], p[i, 1], p[i, 2], ng[i, 0], ng[i, 1], ng[i, 2],
                                                        d[i, 0], d[i, 1], d[i, 2], eps)


def _load_meshes(desc: SceneDesc, source: str | None, warnings: list[str],
                 mesh_uv: dict | None = None, mesh_nrm: dict | None = None) -> tuple[SceneDesc, dict]:
    """Read every mesh file; a mesh without a ``material`` in the scene takes the materials its
    OBJ names (usemtl + MTL), one shape per material (``name/material``), MTL ``Ke`` as its area
    emitter unless the scene gives one. Returns the description to compile and the object-space
    triangles of each mesh shape by its (new) index."""
    shapes, meshes, problems = [], {}, []
    materials = dict(desc.materials)
    for i, s in enumerate(desc.shapes):
        if s.type != "mesh":
            shapes.append(s)
            continue
        try:
            mesh = load_mesh(s.file, s.shape_index,
                             {None: "file", False: "smooth", True: "face"}[getattr(s, "face_normals", None)])
        except (ValueError, OSError) as exc:
            problems.append(f"shapes[{i}].file: {cut(str(exc), 200)}")  # trimesh's messages can be long
            continue
        for w in mesh.warnings:
            if w not in warnings:
                warnings.append(w)
                log.warning("lightnet: warning: %s", w)
        used = np.unique(mesh.tri_group)
        if s.material != "__default__" or all(mesh.groups[g] is None for g in used):
            meshes[len(shapes)] = mesh.triangles
            if mesh_uv is not None:
                mesh_uv[len(shapes)] = mesh.tri_uv
            if mesh_nrm is not None:
                mesh_nrm[len(shapes)] = mesh.tri_normals
            shapes.append(s)
            continue
        for g in used:
            mat = mesh.groups[g]
            sub = dataclasses.replace(s)
            if mat is not None:
                key = f"__mtl__{i}__{mat.name}"
                materials[key] = mtl_material_desc(key, mat)
                sub.material, sub.name = key, f"{s.name}/{mat.name}"
                if s.radiance is None and mat.ke is not None and mat.ke.max() > 0:
                    sub.radiance = mat.ke
            meshes[len(shapes)] = mesh.triangles[mesh.tri_group == g]
            if mesh_uv is not None:
                mesh_uv[len(shapes)] = None if mesh.tri_uv is None else mesh.tri_uv[mesh.tri_group == g]
            if mesh_nrm is not None:
                mesh_nrm[len(shapes)] = None if mesh.tri_normals is None else mesh.tri_normals[mesh.tri_group == g]
            shapes.append(sub)
    if problems:
        raise ValidationError(problems, source)
    return dataclasses.replace(desc, shapes=shapes, materials=materials), meshes


def _shading_corners(tris: list, tri_sn: list, tri_normal: np.ndarray) -> np.ndarray | None:
    """(T,3,3) float32 corner normals of every triangle when some mesh has them (a flat shape's
    corners are its face normal), else None."""
    if all(c is None for c in tri_sn):
        return None
    parts, at = [], 0
    for t, c in zip(tris, tri_sn):
        parts.append(np.repeat(tri_normal[at:at + len(t), None, :], 3, axis=1) if c is None else c)
        at += len(t)
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float32)


def _say_flat_kinds(sc: Scene, desc: SceneDesc, tri_sn: list) -> None:
    """One warning naming the smooth meshes whose material is not diffuse: mirror, glass and the
    BSDF library's kinds reflect about the geometric normal (docs/materials.md, Shading normals)."""
    if sc.tri_shading is None:
        return
    tri_shapes = [i for i, s in enumerate(desc.shapes) if s.type != "sphere"]
    named = [desc.shapes[i].name for i, c in zip(tri_shapes, tri_sn)
             if c is not None and sc.materials.kind[sc.shape_material[i]] != DIFFUSE]
    if named:
        w = (f"shading normals are drawn on diffuse surfaces only: {len(named)} smooth mesh shape(s) of other "
             f"materials ({', '.join(repr(n) for n in named[:4])}{' and more' if len(named) > 4 else ''}) "
             "reflect about their face normals")
        sc.warnings.append(w)
        log.warning("lightnet: warning: %s", w)


def template_uv(kind: str) -> np.ndarray | None:
    """Corner uvs of a built-in shape's triangles, as Mitsuba's: a rectangle's (x + 1) / 2,
    (y + 1) / 2 over [-1, 1]^2; None for the others (a texture on them is an error)."""
    if kind != "rectangle":
        return None
    return (TEMPLATES[kind][..., :2] + 1.0) * 0.5


def _mean_where_no_uv(desc: SceneDesc, mesh_uv: dict, warnings: list[str]) -> SceneDesc:
    """A shape whose material is textured but which has no texture coordinates (a cube, disk,
    sphere, a PLY or serialized mesh, an OBJ with a face without vt) gets a copy of the material
    drawing the texture's mean colour, said in one warning naming the shapes (docs/materials.md)."""
    shapes, materials, said = list(desc.shapes), dict(desc.materials), []
    for i, s in enumerate(shapes):
        m = materials.get(s.material)
        if m is None or getattr(m, "reflectance_texture", None) is None or m.texture_mean_only:
            continue
        has_uv = s.type == "rectangle" or (s.type == "mesh" and mesh_uv.get(i) is not None)
        if has_uv:
            continue
        key = f"{s.material} (texture mean)"
        if key not in materials:
            materials[key] = dataclasses.replace(m, name=key, texture_mean_only=True)
        shapes[i] = dataclasses.replace(s, material=key)
        said.append(f"{s.name!r} ({s.material!r})")
    if not said:
        return desc
    w = (f"textured materials drawn with their texture's mean colour on {len(said)} shape(s) without texture "
         f"coordinates: {', '.join(said[:4])}" + (f" and {len(said) - 4} more" if len(said) > 4 else ""))
    warnings.append(w)
    log.warning("lightnet: warning: %s", w)
    return dataclasses.replace(desc, shapes=shapes, materials=materials)


def _texture_coordinates(sc: Scene, desc: SceneDesc, tris: list, tri_uv: list, sph_s: list,
                         source: str | None) -> np.ndarray | None:
    """(T,3,2) corner uvs of every triangle where some material is textured, else None (a shape
    without uvs has none of its materials textured: ``_mean_where_no_uv``)."""
    if not sc.materials.has_textures or not (sc.materials.texture[sc.shape_material] >= 0).any():
        return None
    parts = [np.zeros((len(t), 3, 2)) if uv is None else np.asarray(uv, dtype=np.float64).reshape(len(t), 3, 2)
             for t, uv in zip(tris, tri_uv)]
    return np.concatenate(parts) if parts else np.zeros((0, 3, 2))


def _check_emitter_areas(sc: Scene, source: str | None) -> None:
    """An emitter whose area is zero, or a trillionth of the scene's squared size, emits nothing
    visible: a black render that looks plausible. Reject it, naming the shape."""
    area = np.bincount(sc.tri_shape, weights=sc.tri_area, minlength=len(sc.shape_radiance))
    if len(sc.sphere_shape):
        np.add.at(area, sc.sphere_shape, 4 * np.pi * sc.sphere_radius ** 2)
    power = area * sc.shape_radiance.max(axis=1)
    tiny = 1e-12 * sc.extent ** 2
    ok = (area > tiny) & np.isfinite(area) & (power > 0) & np.isfinite(power)
    bad = np.nonzero(sc.shape_emissive & ~ok)[0]
    if len(bad):
        raise ValidationError([f"shapes[{i}].emitter: the shape's area is {area[i]:.3g} after to_world "
                               f"(the scene is {sc.extent:.3g} across), so it would emit nothing visible"
                               for i in bad[:10]], source)


def load_scene(path: str | Path) -> Scene:
    """Load, validate and compile a scene file."""
    return Scene(load_scene_file(path), source=str(path))
