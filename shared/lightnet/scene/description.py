"""Reading and validating a scene file (YAML, JSON, Mitsuba XML: scene/readers.py) into plain, checked descriptions.

The format is documented in docs/scene-format.md. Every problem is reported with its path.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import limits
from ..documents import shown
from ..errors import ValidationError
from .checks import Problems, check_keys, join, read_choice, read_matrix, read_number, read_rgb, read_vector
from .environment import EnvMapDesc
from .readers import MESH_SUFFIXES, read_scene_source
from .textures import texture_path
from .transform import look_at

# diffuse, mirror and dielectric are drawn by every op; the others only by the BSDF library
# (scene/bsdfs: pathtrace draws them, the other ops refuse a scene holding one, docs/materials.md).
MATERIAL_TYPES = {"diffuse", "mirror", "dielectric", "conductor", "roughconductor", "roughdielectric", "plastic",
                  "roughplastic", "phong"}
DISTRIBUTIONS = {"ggx", "beckmann"}
SHAPE_TYPES = {"rectangle", "cube", "disk", "sphere", "mesh"}
FOV_AXES = {"x", "y", "smaller", "larger"}
FILTER_TYPES = {"box", "tent", "gaussian"}  # reconstruction filters (render/filters.py)

log = logging.getLogger("lightnet.scene")


@dataclass(frozen=True)
class FilterDesc:
    """The film's reconstruction filter, as Mitsuba 3 defines it (render/filters.py samples it)."""

    type: str = "box"
    radius: float = 0.5    # pixels; tent: 1 by default, gaussian: 4 stddev
    stddev: float = 0.5    # gaussian only


@dataclass
class CameraDesc:
    to_world: np.ndarray
    fov: float
    fov_axis: str
    width: int
    height: int
    filter: FilterDesc = field(default_factory=FilterDesc)
    # Primary rays start near_clip and end far_clip along the camera's axis (Mitsuba's perspective
    # sensor); None: from the eye to infinity, as before these existed.
    near_clip: float | None = None
    far_clip: float | None = None
    spp: int | None = None  # the scene's default samples per pixel, where --spp / spp= is not given


@dataclass
class MaterialDesc:
    name: str
    type: str
    reflectance: np.ndarray = field(default_factory=lambda: np.full(3, 0.5))  # diffuse (plastic, phong: kd)
    ior: float = 1.5
    twosided: bool = False
    # The BSDF library's kinds (docs/scene-format.md names which kind reads which).
    specular_reflectance: np.ndarray = field(default_factory=lambda: np.ones(3))
    specular_transmittance: np.ndarray = field(default_factory=lambda: np.ones(3))
    eta: np.ndarray = field(default_factory=lambda: np.zeros(3))   # conductors: complex IOR eta + i k
    k: np.ndarray = field(default_factory=lambda: np.ones(3))
    alpha: float = 0.1
    distribution: str = "beckmann"
    exponent: float = 30.0
    nonlinear: bool = False
    # diffuse: a texture drawn for reflectance (scene/textures.py); ``reflectance`` is then its
    # mean colour, what ops that do not draw textures use (docs/materials.md).
    reflectance_texture: Any = None
    texture_mean_only: bool = False   # the texture's mean colour, drawn on a shape without uvs (warned)


@dataclass
class ShapeDesc:
    name: str
    type: str
    material: str
    to_world: np.ndarray
    radiance: np.ndarray | None = None  # area emitter, one-sided along the shape normal
    file: Path | None = None
    center: np.ndarray | None = None
    radius: float | None = None
    shape_index: int | None = None  # which mesh of a Mitsuba .serialized file
    flip_normals: bool = False  # triangles' winding reversed (Mitsuba's flip_normals): normals, emitting side
    # Shading normals of a mesh (scene/normals.py): None = the file's vertex normals where it has
    # them, else flat; False = those, else smooth normals computed as Mitsuba does; True = flat.
    face_normals: bool | None = None


@dataclass
class PointLightDesc:
    """A delta light (docs/scene-format.md "emitters"): ``point``, ``spot`` or ``directional``.
    ``intensity`` is W sr^-1 (point, spot: the peak, on the axis) or the irradiance E (directional);
    ``direction``: the spot's axis or the directional light's travel direction (unit)."""
    position: np.ndarray
    intensity: np.ndarray
    kind: str = "point"
    direction: np.ndarray | None = None
    cutoff_angle: float = 0.0    # spot: radians; no light beyond
    beam_width: float = 0.0      # spot: radians; full intensity within, linear falloff in angle to the cutoff


@dataclass
class SceneDesc:
    camera: CameraDesc
    materials: dict[str, MaterialDesc]
    shapes: list[ShapeDesc]
    point_lights: list[PointLightDesc]
    base_dir: Path
    # Files read besides the meshes (a Mitsuba XML's includes and textures): see dependencies.py.
    extra_files: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # approximations made reading it (already logged)
    environment: np.ndarray | EnvMapDesc | None = None   # `constant` radiance or an envmap (scene/environment.py)


def load_scene_file(path: str | Path) -> SceneDesc:
    """Parse and validate a scene file, read by the reader its suffix names (scene/readers.py:
    YAML or JSON, Mitsuba XML); raises ValidationError listing every problem."""
    path = Path(path)
    src = read_scene_source(path)
    for w in src.warnings:  # said once, as the scene loads (a Mitsuba translation's approximations)
        log.warning("lightnet: warning: %s", w)
    desc = parse_scene(src.doc, src.base_dir, source=str(path))
    desc.extra_files = src.files
    desc.warnings = list(src.warnings)
    return desc


def parse_scene(doc: Any, base_dir: Path, source: str | None = None) -> SceneDesc:
    probs = Problems()
    if not isinstance(doc, dict):
        raise ValidationError(["the scene must be a mapping with camera, materials, shapes"], source)
    check_keys(doc, {"camera", "materials", "shapes", "emitters"}, "", probs, required={"camera", "shapes"})
    camera = _camera(doc.get("camera", {}), probs)
    materials = _materials(doc.get("materials", {}), probs, base_dir)
    shapes = _shapes(doc.get("shapes", []), materials, base_dir, probs)
    env_docs: list[tuple[str, dict]] = []
    points = _emitters(doc.get("emitters", []), probs, env_docs)
    environment = _environment(env_docs, probs, base_dir)
    if "shapes" in doc and isinstance(doc["shapes"], list) and not doc["shapes"]:
        probs.add("shapes", "empty scene: no shapes")
    if not probs and not points and environment is None and not any(
            s.radiance is not None and s.radiance.max() > 0 for s in shapes):
        probs.add("emitters", "no emitter: add an area emitter to a shape or a point light")
    if probs:
        raise ValidationError(probs.items, source)
    return SceneDesc(camera, materials, shapes, points, base_dir, environment=environment)


def _environment(es: list[tuple[str, dict]], probs: Problems, base_dir: Path) -> np.ndarray | EnvMapDesc | None:
    """The scene's one environment: a `constant` emitter's radiance or an `envmap` (None: none)."""
    if len(es) > 1:
        probs.add(es[1][0], f"at most one 'constant' or 'envmap' environment, got {len(es)}")
    out = None
    for path, e in es[:1]:
        if e.get("type") == "envmap":
            check_keys(e, {"type", "filename", "to_world", "scale"}, path, probs, required={"filename"})
            if e.get("filename") is not None and not str(e.get("filename")).lower().endswith(".exr"):
                probs.add(join(path, "filename"), f"an envmap is a lat-long EXR image, got {shown(e.get('filename'))}")
                return None
            f = texture_path(e.get("filename"), base_dir, join(path, "filename"), probs)
            m = read_matrix(e["to_world"], join(path, "to_world"), probs) if "to_world" in e else np.eye(4)
            scale = read_number(e, "scale", path, probs, default=1.0, minimum=0.0, exclusive_min=True)
            return EnvMapDesc(f, m, scale) if f is not None and m is not None else None
        check_keys(e, {"type", "radiance"}, path, probs, required={"radiance"})
        out = read_rgb(e.get("radiance", 0), join(path, "radiance"), probs)
        if out is not None and out.max() <= 0:
            probs.add(join(path, "radiance"), "a constant environment must emit in some channel")
            out = None
    return out


def _camera(c: Any, probs: Problems) -> CameraDesc:
    default = CameraDesc(np.eye(4), 40.0, "smaller", 1, 1)
    if not isinstance(c, dict):
        probs.add("camera", "expected a mapping")
        return default
    check_keys(c, {"to_world", "look_at", "fov", "fov_axis", "width", "height", "filter", "near_clip", "far_clip",
                   "spp"}, "camera", probs, required={"fov", "width", "height"})
    m = np.eye(4)
    if "to_world" in c and "look_at" in c:
        probs.add("camera", "give either to_world or look_at, not both")
    elif "to_world" in c:
        m = read_matrix(c["to_world"], "camera.to_world", probs)
    elif "look_at" in c:
        la = c["look_at"]
        if not isinstance(la, dict):
            probs.add("camera.look_at", "expected a mapping with origin, target, up")
        else:
            check_keys(la, {"origin", "target", "up"}, "camera.look_at", probs, required={"origin", "target"})
            o = read_vector(la.get("origin", [0, 0, 0]), 3, "camera.look_at.origin", probs)
            t = read_vector(la.get("target", [0, 0, 1]), 3, "camera.look_at.target", probs)
            u = read_vector(la.get("up", [0, 1, 0]), 3, "camera.look_at.up", probs)
            if o is not None and t is not None and u is not None:
                if np.linalg.norm(t - o) == 0:
                    probs.add("camera.look_at", "origin and target coincide")
                elif np.linalg.norm(np.cross(u, t - o)) < 1e-12:
                    probs.add("camera.look_at.up", "parallel to the viewing direction")
                else:
                    m = look_at(o, t, u)
    else:
        probs.add("camera", "missing to_world or look_at")
    fov = read_number(c, "fov", "camera", probs, default=40.0, minimum=0, exclusive_min=True, maximum=179.0)
    axis = read_choice(c.get("fov_axis", "smaller"), FOV_AXES, "camera.fov_axis", probs) or "smaller"
    w = read_number(c, "width", "camera", probs, default=1, minimum=1, maximum=16384, integer=True)
    h = read_number(c, "height", "camera", probs, default=1, minimum=1, maximum=16384, integer=True)
    desc = CameraDesc(m if m is not None else np.eye(4), float(fov), str(axis), int(w), int(h))
    if "filter" in c:
        desc.filter = _filter(c["filter"], probs)
    for key in ("near_clip", "far_clip"):
        if key in c:
            setattr(desc, key, float(read_number(c, key, "camera", probs, default=1.0, minimum=0,
                                                 exclusive_min=True, maximum=1e30)))
    if desc.near_clip is not None and desc.far_clip is not None and desc.far_clip <= desc.near_clip:
        probs.add("camera.far_clip", f"must be above near_clip ({desc.near_clip:g}), got {desc.far_clip:g}")
    if "spp" in c:
        desc.spp = int(read_number(c, "spp", "camera", probs, default=16, minimum=1, maximum=1 << 20, integer=True))
    return desc


def _filter(f: Any, probs: Problems) -> FilterDesc:
    """camera.filter: {type: box | tent | gaussian, radius (tent), stddev (gaussian)}, Mitsuba's defaults."""
    if not isinstance(f, dict):
        probs.add("camera.filter", "expected a mapping {type: box | tent | gaussian, ...}")
        return FilterDesc()
    t = read_choice(f.get("type"), FILTER_TYPES, "camera.filter.type", probs)
    if t is None:
        return FilterDesc()
    check_keys(f, {"type", "radius"} if t == "tent" else {"type", "stddev"} if t == "gaussian" else {"type"},
               "camera.filter", probs)
    if t == "tent":
        return FilterDesc("tent", float(read_number(f, "radius", "camera.filter", probs, default=1.0, minimum=0,
                                                    exclusive_min=True, maximum=16.0)))
    if t == "gaussian":
        sd = float(read_number(f, "stddev", "camera.filter", probs, default=0.5, minimum=0, exclusive_min=True,
                               maximum=4.0))
        return FilterDesc("gaussian", 4.0 * sd, sd)
    return FilterDesc()


def _material(name: str, d: Any, path: str, probs: Problems, base_dir: Path | None = None) -> MaterialDesc:
    if not isinstance(d, dict):
        probs.add(path, "expected a mapping with a type")
        return MaterialDesc(name, "diffuse")
    t = read_choice(d.get("type"), MATERIAL_TYPES, join(path, "type"), probs)
    if t is None:
        return MaterialDesc(name, "diffuse")
    if t not in ("diffuse", "mirror", "dielectric"):
        return _library_material(name, t, d, path, probs, base_dir)
    allowed = {"type", "reflectance", "twosided"} if t != "dielectric" else {"type", "ior"}
    check_keys(d, allowed, path, probs)
    mat = MaterialDesc(name, t)
    if t == "diffuse" and isinstance(d.get("reflectance"), dict):
        from .textures import read_texture  # a texture (docs/scene-format.md, "Textures")
        if base_dir is None:
            probs.add(join(path, "reflectance"), "a texture needs the scene file's folder")
        else:
            mat.reflectance_texture = read_texture(d["reflectance"], join(path, "reflectance"), base_dir, probs)
    elif t == "diffuse":
        r = read_rgb(d.get("reflectance", 0.5), join(path, "reflectance"), probs)
        if r is not None and r.max() > 1:
            probs.add(join(path, "reflectance"), f"albedo above 1 creates energy, got {shown(r.tolist())}")
        mat.reflectance = r if r is not None else mat.reflectance
    elif t == "mirror":
        r = read_rgb(d.get("reflectance", 1.0), join(path, "reflectance"), probs)
        mat.reflectance = r if r is not None else np.ones(3)
    else:
        mat.ior = float(read_number(d, "ior", path, probs, default=1.5, minimum=1.0, maximum=4.0))
        mat.reflectance = np.ones(3)
    tw = d.get("twosided", False)
    if not isinstance(tw, bool):
        probs.add(join(path, "twosided"), f"expected true or false, got {shown(tw)}")
    # Glass has an inside, so it must be two-sided; mirrors are drawn two-sided too (Mitsuba's
    # one-sided conductors are said so by the XML reader).
    mat.twosided = bool(tw) or t != "diffuse"
    return mat


_LIBRARY_KEYS = {
    "conductor": {"material", "eta", "k", "specular_reflectance", "twosided"},
    "roughconductor": {"material", "eta", "k", "specular_reflectance", "alpha", "distribution", "twosided"},
    "roughdielectric": {"ior", "alpha", "distribution", "specular_reflectance", "specular_transmittance"},
    "plastic": {"diffuse_reflectance", "specular_reflectance", "ior", "nonlinear", "twosided"},
    "roughplastic": {"diffuse_reflectance", "specular_reflectance", "ior", "nonlinear", "alpha", "distribution",
                     "twosided"},
    "phong": {"diffuse_reflectance", "specular_reflectance", "exponent", "twosided"},
}


def _flag(d: dict, key: str, path: str, probs: Problems) -> bool:
    v = d.get(key, False)
    if not isinstance(v, bool):
        probs.add(join(path, key), f"expected true or false, got {shown(v)}")
        return False
    return v


def _library_material(name: str, t: str, d: dict, path: str, probs: Problems,
                      base_dir: Path | None = None) -> MaterialDesc:
    """A material of the BSDF library's kinds (scene/bsdfs), its parameters checked by name."""
    check_keys(d, {"type"} | _LIBRARY_KEYS[t], path, probs)
    mat = MaterialDesc(name, t)

    def rgb(key: str, default, at_most_one: bool = False) -> np.ndarray:
        r = read_rgb(d.get(key, default), join(path, key), probs)
        if r is not None and at_most_one and r.max() > 1:
            probs.add(join(path, key), f"above 1 creates energy, got {shown(r.tolist())}")
        return r if r is not None else np.broadcast_to(np.asarray(default, dtype=np.float64), 3).copy()

    if t in ("conductor", "roughconductor"):
        mat.specular_reflectance = rgb("specular_reflectance", 1.0, at_most_one=True)
        if "material" in d and ("eta" in d or "k" in d):
            probs.add(path, "give either material or eta and k, not both")
        elif "eta" in d or "k" in d:
            mat.eta, mat.k = rgb("eta", 0.0), rgb("k", 1.0)
        else:
            from .bsdfs import CONDUCTORS, conductor_ior
            metal = d.get("material", "none")
            ior = conductor_ior(metal) if isinstance(metal, str) else None
            if ior is None:
                probs.add(join(path, "material"), f"unknown conductor {shown(metal)} (known: "
                          f"{shown(sorted(CONDUCTORS), 400)})")
            else:
                mat.eta, mat.k = np.array(ior[0]), np.array(ior[1])
        mat.reflectance = mat.specular_reflectance
    if t in ("roughconductor", "roughdielectric", "roughplastic"):
        mat.alpha = float(read_number(d, "alpha", path, probs, default=0.1, minimum=1e-3, maximum=1.0))
        mat.distribution = read_choice(d.get("distribution", "beckmann"), DISTRIBUTIONS,
                                       join(path, "distribution"), probs) or "beckmann"
    if t in ("roughdielectric", "plastic", "roughplastic"):
        mat.ior = float(read_number(d, "ior", path, probs, default=1.5, minimum=1.0, maximum=4.0))
    if t == "roughdielectric":
        mat.specular_reflectance = rgb("specular_reflectance", 1.0, at_most_one=True)
        mat.specular_transmittance = rgb("specular_transmittance", 1.0, at_most_one=True)
        mat.reflectance = np.ones(3)
    if t in ("plastic", "roughplastic", "phong") and isinstance(d.get("diffuse_reflectance"), dict):
        from .textures import read_texture  # drawn by pathtrace (docs/scene-format.md, "Textures")
        if base_dir is None:
            probs.add(join(path, "diffuse_reflectance"), "a texture needs the scene file's folder")
        else:
            mat.reflectance_texture = read_texture(d["diffuse_reflectance"], join(path, "diffuse_reflectance"),
                                                   base_dir, probs)
        mat.reflectance = np.zeros(3)   # its mean, once read (MaterialTable); energy checked there
        mat.specular_reflectance = rgb("specular_reflectance", 0.2 if t == "phong" else 1.0, at_most_one=True)
    elif t in ("plastic", "roughplastic", "phong"):
        mat.reflectance = rgb("diffuse_reflectance", 0.5, at_most_one=True)
        mat.specular_reflectance = rgb("specular_reflectance", 0.2 if t == "phong" else 1.0, at_most_one=True)
    if t in ("plastic", "roughplastic"):
        mat.nonlinear = _flag(d, "nonlinear", path, probs)
    if t == "phong":
        mat.exponent = float(read_number(d, "exponent", path, probs, default=30.0, minimum=0.0, maximum=1e6))
        total = mat.reflectance + mat.specular_reflectance
        if total.max() > 1:
            probs.add(join(path, "specular_reflectance"), "diffuse_reflectance + specular_reflectance above 1 "
                      f"creates energy, got {shown(total.tolist())}")
    # A dielectric has an inside, so it is two-sided; the others are one-sided unless said (Mitsuba).
    mat.twosided = True if t == "roughdielectric" else _flag(d, "twosided", path, probs)
    return mat


def _materials(ms: Any, probs: Problems, base_dir: Path | None = None) -> dict[str, MaterialDesc]:
    if not isinstance(ms, dict):
        probs.add("materials", "expected a mapping from names to materials")
        return {}
    return {str(k): _material(str(k), v, join("materials", str(k)), probs, base_dir) for k, v in ms.items()}


def _mappings(v: Any, key: str, items: str, probs: Problems, not_mapping: str):
    """(index, path, entry) for each mapping in the list ``v`` at the top-level ``key``; every
    other entry, or a ``v`` that is no list, recorded as a problem."""
    if not isinstance(v, list):
        probs.add(key, f"expected a list of {items}")
        return
    for i, e in enumerate(v):
        if isinstance(e, dict):
            yield i, join(key, i), e
        else:
            probs.add(join(key, i), not_mapping)


def _shapes(ss: Any, materials: dict[str, MaterialDesc], base_dir: Path, probs: Problems) -> list[ShapeDesc]:
    out = []
    for i, path, s in _mappings(ss, "shapes", "shapes", probs, "expected a mapping with a type"):
        t = read_choice(s.get("type"), SHAPE_TYPES, join(path, "type"), probs)
        if t is None:
            continue
        allowed = {"type", "name", "to_world", "material", "emitter"}
        allowed |= {"file", "shape_index", "face_normals"} if t == "mesh" else {"center", "radius"} if t == "sphere" else set()
        allowed |= {"flip_normals"} if t != "sphere" else set()
        check_keys(s, allowed, path, probs, required={"file"} if t == "mesh" else set())
        name = s.get("name", f"{t}{i}")
        if not isinstance(name, str):
            probs.add(join(path, "name"), f"expected a string, got {shown(name)}")
            name = f"{t}{i}"
        m = read_matrix(s["to_world"], join(path, "to_world"), probs) if "to_world" in s else np.eye(4)
        mat = s.get("material", None)
        mat_name = _shape_material(mat, materials, path, probs, str(i), base_dir)
        shape = ShapeDesc(name, t, mat_name, m if m is not None else np.eye(4))
        if "flip_normals" in s:
            shape.flip_normals = _flag(s, "flip_normals", path, probs)
        if "face_normals" in s:
            shape.face_normals = _flag(s, "face_normals", path, probs)
        if "emitter" in s:
            shape.radiance = _area_emitter(s["emitter"], join(path, "emitter"), probs)
        if t == "sphere":
            shape.center = read_vector(s.get("center", [0, 0, 0]), 3, join(path, "center"), probs)
            shape.radius = read_number(s, "radius", path, probs, default=1.0, minimum=0, exclusive_min=True)
            if m is not None:
                sv = np.linalg.svd(m[:3, :3], compute_uv=False)
                if sv.max() - sv.min() > 1e-6 * sv.max():
                    probs.add(join(path, "to_world"), "a sphere's to_world must scale uniformly")
        if t == "mesh":
            shape.file = _mesh_path(s.get("file"), base_dir, join(path, "file"), probs)
            if "shape_index" in s or (shape.file is not None and shape.file.suffix.lower() == ".serialized"):
                shape.shape_index = int(read_number(s, "shape_index", path, probs, default=0, minimum=0,
                                                    maximum=2 ** 31, integer=True))
        out.append(shape)
    return out


def _shape_material(mat: Any, materials: dict[str, MaterialDesc], path: str, probs: Problems, index: str,
                    base_dir: Path | None = None) -> str:
    if isinstance(mat, dict):
        key = f"__inline__{index}"  # by index: shape names need not be unique
        materials[key] = _material(key, mat, join(path, "material"), probs, base_dir)
        return key
    if isinstance(mat, str) and mat in materials:
        return mat
    if mat is not None:
        probs.add(join(path, "material"), f"unknown material {shown(mat)} (defined: "
                  f"{shown(sorted(k for k in materials if not k.startswith('__')), 120)})")
    materials.setdefault("__default__", MaterialDesc("__default__", "diffuse"))
    return "__default__"


def _area_emitter(e: Any, path: str, probs: Problems) -> np.ndarray | None:
    if not isinstance(e, dict):
        probs.add(path, "expected a mapping {type: area, radiance: [r, g, b]}")
        return None
    check_keys(e, {"type", "radiance"}, path, probs, required={"radiance"})
    if e.get("type", "area") != "area":
        probs.add(join(path, "type"), f"shapes carry only 'area' emitters, got {shown(e.get('type'))}")
    return read_rgb(e["radiance"], join(path, "radiance"), probs) if "radiance" in e else None


def _mesh_kinds() -> str:
    """``.obj, .ply and Mitsuba .serialized``: the mesh suffixes of scene/readers.py, for messages."""
    names = [d if s in d else s for s, d in MESH_SUFFIXES.items()]
    return ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else names[0]


def _mesh_path(f: Any, base_dir: Path, path: str, probs: Problems) -> Path | None:
    if f is None:
        return None
    if not isinstance(f, str) or not f:
        probs.add(path, f"expected a file path, got {shown(f)}")
        return None
    if "\0" in f:
        probs.add(path, f"{shown(f)}: a file name cannot contain a NUL character")
        return None
    try:
        p = (base_dir / f).resolve()
        if not p.is_relative_to(base_dir.resolve()):
            probs.add(path, f"{shown(f)} escapes the scene's folder")
            return None
        if p.suffix.lower() not in MESH_SUFFIXES:
            probs.add(path, f"{shown(f)}: only {_mesh_kinds()} meshes are supported")
            return None
        if not p.is_file():
            probs.add(path, f"{shown(f)}: no such file")
            return None
        with open(p, "rb"):
            pass
        size = p.stat().st_size
    except OSError as exc:
        probs.add(path, f"{shown(f)}: unreadable ({exc.strerror or exc})")
        return None
    cap = limits.limit(limits.MESH_BYTES)
    if size > cap:
        probs.add(path, f"{shown(f)} is {limits.format_bytes(size)}, above the {limits.format_bytes(cap)} "
                  "limit for meshes (LIGHTNET_MAX_MESH_BYTES)")
        return None
    return p


def _emitters(es: Any, probs: Problems, environments: list[tuple[str, dict]]) -> list[PointLightDesc]:
    """The delta lights; `constant` entries go to ``environments`` as (path, entry)."""
    out = []
    for _, path, e in _mappings(es, "emitters", "point lights", probs, "expected a mapping"):
        kind = e.get("type")
        if kind in ("constant", "envmap"):
            environments.append((path, e))
            continue
        if kind not in ("point", "spot", "directional"):
            probs.add(join(path, "type"), "stand-alone emitters must be 'point', 'spot', 'directional', "
                      f"'constant' or 'envmap' (area emitters go on shapes), got {shown(kind)}")
            continue
        if kind == "directional":
            check_keys(e, {"type", "direction", "irradiance"}, path, probs, required={"direction", "irradiance"})
            pos, power_key = np.zeros(3), "irradiance"
        elif kind == "spot":
            check_keys(e, {"type", "position", "direction", "intensity", "cutoff_angle", "beam_width"}, path,
                       probs, required={"position", "direction", "intensity"})
            pos, power_key = read_vector(e.get("position", [0, 0, 0]), 3, join(path, "position"), probs), "intensity"
        else:
            check_keys(e, {"type", "position", "intensity"}, path, probs, required={"position", "intensity"})
            pos, power_key = read_vector(e.get("position", [0, 0, 0]), 3, join(path, "position"), probs), "intensity"
        inten = read_rgb(e.get(power_key, 0), join(path, power_key), probs)
        if inten is not None and inten.max() <= 0:
            probs.add(join(path, power_key), f"a {kind} light must emit in some channel")
            inten = None
        direction, cutoff, beam = None, 0.0, 0.0
        if kind != "point":
            direction = read_vector(e.get("direction", [0, 0, 1]), 3, join(path, "direction"), probs)
            if direction is not None:
                norm = float(np.linalg.norm(direction))
                if not norm > 0:
                    probs.add(join(path, "direction"), "must not be the zero vector")
                    direction = None
                else:
                    direction = direction / norm
        if kind == "spot":
            # Degrees, as Mitsuba's spot takes them (defaults too: 20 degrees, beam 3/4 of the cutoff).
            cut_deg = read_number(e, "cutoff_angle", path, probs, default=20.0, minimum=0.0,
                                  exclusive_min=True, maximum=90.0)
            beam_deg = read_number(e, "beam_width", path, probs, default=cut_deg * 0.75, minimum=0.0,
                                   maximum=cut_deg)
            cutoff, beam = math.radians(cut_deg), math.radians(beam_deg)
        if pos is not None and inten is not None and (kind == "point" or direction is not None):
            out.append(PointLightDesc(pos, inten, kind, direction, cutoff, beam))
    return out
