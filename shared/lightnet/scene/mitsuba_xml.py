"""Mitsuba 0.6 and 3 scene XML translated into lightnet's scene document (docs/scene-format.md).

The result is the same plain mapping a YAML scene file holds, so it is validated by the same
``parse_scene`` and ``lightnet convert`` can write it out. Both dialects: property names are
compared in snake case (``toWorld`` is ``to_world``, ``intIOR`` is ``int_ior``).

BSDFs map onto lightnet's materials (docs/materials.md): diffuse, dielectric, conductor,
roughconductor, roughdielectric, plastic, roughplastic and phong as Mitsuba defines them. What
cannot be drawn exactly yet is drawn as the nearest supported thing and said once per kind
(``ward (line 44 and 5 more) drawn as diffuse ...``); a parameter the kind has but lightnet cannot draw
(anisotropic roughness, a textured exponent) is an error naming it; what cannot be drawn at all is
skipped and said once by element and line. Nothing is dropped silently.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ValidationError
from .bsdfs import CONDUCTORS, conductor_ior
from .transform import look_at
from .xml_reader import Element, read_xml

log = logging.getLogger("lightnet.scene")
MAX_INCLUDES = 64
_CAMEL = re.compile(r"(?<=[a-z0-9])([A-Z])|(?<=[A-Z])([A-Z])(?=[a-z])")
_PARAM = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")
_PROPERTY_TAGS = {"float", "integer", "boolean", "string", "rgb", "srgb", "spectrum", "color", "vector",
                  "point", "transform", "ref", "blackbody"}
_OBJECT_TAGS = {"bsdf", "texture", "emitter", "shape", "sensor", "film", "sampler", "rfilter",
                "integrator", "medium", "phase", "volume"}

# Named IORs (Mitsuba's table, the ones scenes use).
_IOR = {"vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277, "carbon dioxide": 1.00045,
        "water": 1.333, "acetone": 1.36, "ethanol": 1.361, "carbon tetrachloride": 1.461, "glycerol": 1.4729,
        "benzene": 1.501, "silicone oil": 1.52045, "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458,
        "pyrex": 1.47, "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046, "sodium chloride": 1.544,
        "amber": 1.55, "pet": 1.575, "diamond": 2.419}
# Reflecting kinds a <bsdf type="twosided"> makes two-sided (glass has two sides of its own).
_ONE_SIDED = {"diffuse", "conductor", "roughconductor", "plastic", "roughplastic", "phong"}


def snake(name: str) -> str:
    """``toWorld`` -> ``to_world``, ``intIOR`` -> ``int_ior``, ``shapeIndex`` -> ``shape_index``."""
    return _CAMEL.sub(lambda m: "_" + (m.group(1) or m.group(2)), name).lower()


@dataclass
class MitsubaScene:
    """The translated document, what was approximated or skipped (one line each), and the XML's
    folder (mesh paths in ``doc`` are relative to it)."""

    doc: dict
    warnings: list[str]
    base_dir: Path
    files: list[Path] = field(default_factory=list)  # included XML files and textures it read


def read_mitsuba(path: str | Path) -> MitsubaScene:
    """Translate a Mitsuba XML scene; ValidationError listing every hard problem (by line)."""
    path = Path(path)
    conv = _Converter(path.resolve().parent, str(path))
    doc = conv.convert(read_xml(path))
    return MitsubaScene(doc, conv.warnings(), path.resolve().parent, list(dict.fromkeys(conv.files)))


def report(warnings: list[str]) -> None:
    """Each translation warning once, on the ``lightnet.scene`` logger (stderr by default)."""
    for w in warnings:
        log.warning("lightnet: warning: %s", w)


@dataclass
class _Note:
    text: str
    lines: list[int] = field(default_factory=list)

    def render(self) -> str:
        more = f" and {len(self.lines) - 1} more" if len(self.lines) > 1 else ""
        return self.text.replace("{where}", f"line {self.lines[0]}{more}")


class _Converter:
    def __init__(self, base_dir: Path, source: str):
        self.base = base_dir
        self.source = source
        self.problems: list[str] = []
        self.notes: dict[tuple, _Note] = {}
        self.params: dict[str, str] = {}
        self.ids: dict[str, Element] = {}
        self.materials: dict[str, dict] = {}
        self.material_of: dict[int, str] = {}  # id(bsdf element) -> material name
        self.groups: dict[int, list[dict]] = {}  # id(shapegroup element) -> its translated shapes
        self.includes = 0
        self.files: list[Path] = []
        self.dialect = "0.6"

    # --- reporting --------------------------------------------------------------------------

    def note(self, key: tuple, el: Element, text: str) -> None:
        """Say ``text`` once per ``key``; ``{where}`` becomes the first line and how many more."""
        n = self.notes.setdefault(key, _Note(text))
        n.lines.append(el.line)

    def problem(self, el: Element, text: str) -> None:
        """A hard error, by line (and by file, in an included one)."""
        in_file = "" if str(el.file) == self.source or el.file == Path(self.source) else f"{el.file.name}: "
        self.problems.append(f"{in_file}line {el.line}: {text}")

    def warnings(self) -> list[str]:
        return [n.render() for n in self.notes.values()]

    # --- structure --------------------------------------------------------------------------

    def convert(self, root: Element) -> dict:
        if root.tag != "scene":
            raise ValidationError([f"line {root.line}: the root element must be <scene>, got <{root.tag}>"], self.source)
        version = root.attrs.get("version", "")
        self.dialect = "3" if version.split(".")[0] not in ("0", "") else "0.6"
        top = self._expand(root, 0)
        for el in top:
            if el.tag == "default":
                name, value = el.attrs.get("name"), el.attrs.get("value")
                if name is None or value is None:
                    self.problem(el, "<default> needs name and value")
                else:
                    self.params.setdefault(name, value)
        for el in top:
            self._substitute(el)
        for el in top:
            self._register(el)
        doc: dict[str, Any] = {"materials": self.materials, "shapes": [], "emitters": []}
        sensors = 0
        for el in top:
            if el.tag == "default":
                continue
            if el.tag == "sensor":
                sensors += 1
                if sensors == 1:
                    doc["camera"] = self._sensor(el)
                else:
                    self.note(("sensor", "extra"), el, "<sensor> ({where}) skipped: the first sensor is the camera")
            elif el.tag == "shape" and el.attrs.get("type") == "shapegroup":
                pass  # a definition: drawn where an <shape type="instance"> places it
            elif el.tag == "shape" and el.attrs.get("type") == "instance":
                doc["shapes"].extend(self._instance(el))
            elif el.tag == "shape":
                s = self._shape(el)
                if s is not None:
                    doc["shapes"].append(s)
            elif el.tag == "emitter":
                e = self._emitter(el)
                if e is not None:
                    doc["emitters"].append(e)
            elif el.tag in ("bsdf", "texture"):
                pass  # definitions, used where referenced
            elif el.tag in ("integrator", "sampler"):
                self.note((el.tag,), el, f"<{el.tag} type=\"{el.attrs.get('type', '')}\"> ({{where}}) ignored: "
                          "lightnet's lighting comes from the network manifest, its samples from --spp or the "
                          "sensor's <sampler>")
            else:
                self.note(("unsupported", el.tag, el.attrs.get("type")), el,
                          f"<{el.tag}{_type_attr(el)}> ({{where}}) is not supported: skipped")
        if sensors == 0:
            self.problems.append("no <sensor>: lightnet needs a perspective camera")
        if not doc["emitters"]:
            del doc["emitters"]
        if self.problems:
            raise ValidationError(self.problems, self.source)
        return doc

    def _expand(self, root: Element, depth: int) -> list[Element]:
        """Top-level children with <include> files spliced in (inside the scene's folder)."""
        out = []
        for el in root.children:
            if el.tag != "include":
                out.append(el)
                continue
            self._substitute(el)
            name = el.attrs.get("filename", "")
            p = (el.file.parent / name).resolve()
            self.includes += 1
            if depth >= 8 or self.includes > MAX_INCLUDES:
                self.problem(el, "too many or too deeply nested <include>s")
            elif not name or not p.is_relative_to(self.base):
                self.problem(el, f"<include filename={name!r}> must name a file inside the scene's folder")
            elif not p.is_file():
                self.problem(el, f"<include filename={name!r}>: no such file")
            else:
                self.files.append(p)
                sub = read_xml(p)
                if sub.tag != "scene":
                    self.problem(el, f"{name}: the root element must be <scene>")
                else:
                    out.extend(self._expand(sub, depth + 1))
        return out

    def _substitute(self, el: Element) -> None:
        for k, v in el.attrs.items():
            if "$" in v:
                def sub(m, el=el):
                    if m.group(1) not in self.params:
                        self.problem(el, f"${m.group(1)} has no <default name=\"{m.group(1)}\" value=...>")
                        return m.group(0)
                    return self.params[m.group(1)]
                el.attrs[k] = _PARAM.sub(sub, v)
        for c in el.children:
            self._substitute(c)

    def _register(self, el: Element) -> None:
        if "id" in el.attrs and el.tag in _OBJECT_TAGS:
            self.ids.setdefault(el.attrs["id"], el)
        kind = el.attrs.get("type")
        if el.tag == "bsdf" and kind in ("bumpmap", "normalmap"):
            # Said here: scenes often refer to the nested bsdf by its id, never reaching the wrapper.
            self.note(("approx", kind), el, f"{kind} ({{where}}) drawn as its nested bsdf: the {kind} is ignored")
        for c in el.children:
            self._register(c)

    # --- values -----------------------------------------------------------------------------

    def numbers(self, el: Element, text: str | None, n: int | None = None) -> list[float] | None:
        try:
            vals = [float(x) for x in re.split(r"[\s,]+", (text or "").strip()) if x]
        except ValueError:
            vals = None
        if vals is None or (n is not None and len(vals) != n) or not all(math.isfinite(v) for v in vals):
            self.problem(el, f"<{el.tag} name=\"{el.attrs.get('name', '')}\">: expected "
                         f"{n if n else 'some'} numbers, got {str(text)[:40]!r}")
            return None
        return vals

    def color(self, el: Element) -> list[float] | None:
        """rgb, srgb or spectrum as linear RGB."""
        v = el.attrs.get("value", "")
        if el.tag == "spectrum":
            if "filename" in el.attrs:
                self.note(("spectrum-file",), el, "<spectrum filename=...> ({where}) not read: drawn as grey 0.5")
                return [0.5] * 3
            if ":" in v:
                pairs = [p.split(":") for p in re.split(r"[\s,]+", v.strip()) if p]
                vals = self.numbers(el, " ".join(p[-1] for p in pairs))
                if vals is None:
                    return None
                self.note(("spectrum-sampled",), el, "a sampled <spectrum> ({where}) drawn as the grey of its mean")
                g = float(np.mean(vals))
                return [g] * 3
            vals = self.numbers(el, v)
            if vals is None:
                return None
            return [vals[0]] * 3 if len(vals) == 1 else (vals if len(vals) == 3 else self._bad(el, v))
        if el.tag == "blackbody":
            self.note(("blackbody",), el, "<blackbody> ({where}) not supported: drawn as white of its scale")
            return [float(el.attrs.get("scale", 1.0))] * 3
        if el.tag == "srgb" and v.startswith("#") and len(v) == 7:
            try:
                vals = [int(v[i:i + 2], 16) / 255 for i in (1, 3, 5)]
            except ValueError:
                return self._bad(el, v)
        else:
            vals = self.numbers(el, v)
            if vals is None:
                return None
            if len(vals) == 1:
                vals = vals * 3
            if len(vals) != 3:
                return self._bad(el, v)
        if el.tag == "srgb":
            vals = [_srgb_to_linear(x) for x in vals]
        return vals

    def _bad(self, el: Element, v: str):
        self.problem(el, f"<{el.tag}>: expected 1 or 3 numbers, got {v[:40]!r}")
        return None

    def transform(self, el: Element) -> list[list[float]] | None:
        m = np.eye(4)
        for op in el.children:
            a = op.attrs
            if op.tag == "translate":
                v = self.xyz(op)
                if v is None:
                    return None
                t = np.eye(4)
                t[:3, 3] = v
            elif op.tag == "scale":
                v = self.numbers(op, a["value"]) if "value" in a else self.xyz(op, 1.0)
                if v is None or len(v) not in (1, 3):
                    return None
                t = np.diag((v * 3 if len(v) == 1 else v) + [1.0])
            elif op.tag == "rotate":
                axis = self.numbers(op, a["axis"], 3) if "axis" in a and "value" not in a else self.xyz(op)
                angle = self.numbers(op, a.get("angle", "0"), 1)
                if axis is None or angle is None or np.linalg.norm(axis) == 0:
                    self.problem(op, "<rotate> needs a non-zero axis and an angle")
                    return None
                t = np.eye(4)
                t[:3, :3] = _rotation(np.array(axis), math.radians(angle[0]))
            elif op.tag == "matrix":
                v = self.numbers(op, a.get("value"))
                if v is None or len(v) not in (9, 16):
                    self.problem(op, "<matrix> needs 16 (or 9) numbers")
                    return None
                t = np.eye(4)
                if len(v) == 16:
                    t = np.array(v).reshape(4, 4)
                else:
                    t[:3, :3] = np.array(v).reshape(3, 3)
            elif op.tag == "lookat":
                o = self.numbers(op, a.get("origin"), 3)
                tg = self.numbers(op, a.get("target"), 3)
                up = self.numbers(op, a.get("up", "0 1 0"), 3)
                if o is None or tg is None or up is None:
                    return None
                d = np.array(tg) - np.array(o)
                if np.linalg.norm(d) == 0 or np.linalg.norm(np.cross(up, d)) < 1e-12:
                    self.problem(op, "<lookat>: origin equals target, or up is parallel to the view")
                    return None
                t = look_at(np.array(o), np.array(tg), np.array(up))
            else:
                self.note(("transform-op", op.tag), op, f"<{op.tag}> in a <transform> ({{where}}) is not supported: skipped")
                continue
            m = t @ m  # each operation applies after the ones before it
        return m.tolist()

    def xyz(self, el: Element, fill: float = 0.0) -> list[float] | None:
        """A vector written as ``value="x y z"`` or as x, y, z attributes (``fill`` where absent)."""
        if "value" in el.attrs:
            return self.numbers(el, el.attrs["value"], 3)
        try:
            return [float(el.attrs.get(k, fill)) for k in "xyz"]
        except ValueError:
            name = f" name=\"{el.attrs['name']}\"" if "name" in el.attrs else ""
            self.problem(el, f"<{el.tag}{name}>: x, y, z must be numbers")
            return None

    # --- objects ----------------------------------------------------------------------------

    def _sensor(self, el: Element) -> dict:
        p = _Props(self, el)
        kind = el.attrs.get("type", "")
        if kind == "thinlens":
            self.note(("thinlens",), el, "thinlens sensor ({where}) drawn as perspective: no depth of field")
            p.ignore("aperture_radius", "focus_distance")
        elif kind != "perspective":
            self.note(("sensor", kind), el, f"<sensor type=\"{kind}\"> ({{where}}) drawn as perspective")
        cam: dict[str, Any] = {}
        m = p.transform("to_world")
        cam["to_world"] = m if m is not None else np.eye(4).tolist()
        width, height = 768, 576
        film = p.object("film")
        rfilter = None
        if film is not None:
            fp = _Props(self, film)
            width = int(fp.number("width", 768))
            height = int(fp.number("height", 576))
            fp.ignore("gamma", "banner", "pixel_format", "file_format", "component_format", "high_quality_edges",
                      "tonemap_method", "exposure", "attach_log", "sample_border")
            rfilter = fp.object("rfilter")
            fp.done()
        # Mitsuba's film reconstructs with a gaussian (stddev 0.5) where it names no filter.
        cam["filter"] = self._rfilter(rfilter) if rfilter is not None else {"type": "gaussian", "stddev": 0.5}
        fov = p.number("fov", None)
        axis = p.string("fov_axis", "x")
        if fov is None:
            fl = p.string("focal_length", "50mm")
            try:
                f_mm = float(fl.rstrip("m"))
                # As Mitsuba's parse_fov: a 35 mm film's diagonal (36 x 24 mm), whatever fov_axis says.
                fov = math.degrees(2 * math.atan(math.hypot(36.0, 24.0) / (2 * f_mm)))
                axis = "diagonal"
            except ValueError:
                self.problem(el, f"focal_length: expected a length such as 50mm, got {fl[:20]!r}")
                fov = 40.0
        if axis == "diagonal":
            fov = math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * width / math.hypot(width, height)))
            axis = "x"
        sampler = p.object("sampler")
        if sampler is not None:
            sp = _Props(self, sampler)
            count = sp.number("sample_count", None)
            if count is not None:
                if count != int(count) or not 1 <= count <= 1 << 20:
                    self.problem(sampler, f"sampler sample_count: expected an integer from 1 to 2^20, got {count:g}")
                else:
                    cam["spp"] = int(count)  # the default where --spp is not given
            # The sampler's kind and seed choose the noise, not the image: lightnet's own stream does.
            sp.ignore("seed", "scramble", "jitter", "dimension", "pixel_samples")
            sp.done()
        # Mitsuba's perspective sensor clips at 0.01 and 10^4 unless told (both dialects).
        cam["near_clip"] = float(p.number("near_clip", 1e-2))
        cam["far_clip"] = float(p.number("far_clip", 1e4))
        if not 0 < cam["near_clip"] < cam["far_clip"]:
            self.problem(el, f"near_clip {cam['near_clip']:g} and far_clip {cam['far_clip']:g}: "
                         "need 0 < near_clip < far_clip")
        p.ignore("shutter_open", "shutter_close", "shutter_open_time")
        p.done()
        cam.update(fov=fov, fov_axis=axis, width=width, height=height)
        return cam

    def _rfilter(self, el: Element) -> dict:
        """<rfilter type=box|tent|gaussian> as the camera's filter (Mitsuba 3's parameters)."""
        kind = el.attrs.get("type", "")
        p = _Props(self, el)
        out: dict[str, Any] = {"type": kind}
        if kind == "tent":
            out["radius"] = float(p.number("radius", 1.0))
        elif kind == "gaussian":
            out["stddev"] = float(p.number("stddev", 0.5))
        elif kind != "box":
            self.problem(el, f"<rfilter type=\"{kind[:30]}\"> is not supported (box, tent, gaussian): "
                         "the picture would be filtered differently")
            out = {"type": "box"}
        p.done()
        return out

    def _group(self, el: Element) -> list[dict]:
        """The shapes of a <shape type="shapegroup">, translated once (instances copy them)."""
        if id(el) in self.groups:
            return self.groups[id(el)]
        out = []
        for c in el.children:
            if c.tag == "shape" and c.attrs.get("type") in ("shapegroup", "instance"):
                self.problem(c, f"a {c.attrs.get('type')} inside a shapegroup is not supported (nor in Mitsuba)")
            elif c.tag == "shape":
                s = self._shape(c)
                if s is not None and "emitter" in s:
                    self.problem(c, "a shape inside a shapegroup cannot carry an emitter (as in Mitsuba)")
                elif s is not None:
                    out.append(s)
            elif c.tag in _PROPERTY_TAGS or c.tag in _OBJECT_TAGS:
                self.note(("ignored-object", "shapegroup", c.tag), c,
                          f"<{c.tag}{_type_attr(c)}> inside a shapegroup ({{where}}) is not supported: ignored")
        self.groups[id(el)] = out
        return out

    def _instance(self, el: Element) -> list[dict]:
        """A <shape type="instance">: its shapegroup's shapes placed by its to_world, flattened into
        world-space shapes of their own (the same picture as one BVH per group; memory and load time
        grow with the instance count, docs/scene-format.md)."""
        p = _Props(self, el)
        group = p.object("shape")
        m = p.transform("to_world")
        p.done()
        if group is None or group.attrs.get("type") != "shapegroup":
            self.problem(el, "instance: needs a <ref> to a <shape type=\"shapegroup\">")
            return []
        place = np.array(m if m is not None else np.eye(4))
        name = el.attrs.get("id") or f"instance@line{el.line}"
        out = []
        for s in self._group(group):
            t = dict(s, name=f"{name}/{s['name']}")
            t["to_world"] = (place @ np.array(s.get("to_world", np.eye(4)))).tolist()
            out.append(t)
        return out

    def _shape(self, el: Element) -> dict | None:
        kind = el.attrs.get("type", "")
        p = _Props(self, el)
        name = el.attrs.get("id") or f"{kind}@line{el.line}"
        s: dict[str, Any] = {"name": name}
        if kind in ("obj", "ply", "serialized"):
            fname = p.string("filename", None)
            if fname is None:
                self.problem(el, f"shape {kind}: missing filename")
                return None
            rel = (el.file.parent / fname).resolve()
            s["type"] = "mesh"
            s["file"] = str(rel.relative_to(self.base)) if rel.is_relative_to(self.base) else fname
            if kind == "serialized":
                s["shape_index"] = int(p.number("shape_index", 0))
            # Mitsuba shades a mesh with smooth normals (the file's, or computed) unless face_normals
            # is true; so does lightnet (scene/normals.py).
            s["face_normals"] = bool(p.boolean("face_normals", False))
            p.ignore("max_smooth_angle")
            if p.boolean("flip_normals", False):
                s["flip_normals"] = True  # the winding reversed: normals and the emitting side flip
            p.ignore("flip_tex_coords", "collapse")
        elif kind in ("rectangle", "cube", "disk"):
            s["type"] = kind
        elif kind == "sphere":
            s["type"] = "sphere"
            c = p.point("center", None)
            if c is not None:
                s["center"] = c
            s["radius"] = p.number("radius", 1.0)
        else:
            self.note(("unsupported", "shape", kind), el, f"<shape type=\"{kind}\"> ({{where}}) is not supported: skipped")
            return None
        m = p.transform("to_world")
        flip = kind in ("rectangle", "disk", "sphere", "cube") and p.boolean("flip_normals", False)
        if flip and kind in ("rectangle", "disk"):
            # Mirroring z maps the flat shape onto itself with its normal reversed.
            m = (np.array(m if m is not None else np.eye(4)) @ np.diag([1.0, 1.0, -1.0, 1.0])).tolist()
        elif flip and kind == "cube":
            s["flip_normals"] = True
        elif flip:
            self.note(("flip_normals", kind), el, f"flip_normals on a {kind} ({{where}}) is not supported: normals kept")
        if m is not None:
            s["to_world"] = m
        bsdf = p.object("bsdf")
        if bsdf is not None:
            mat = self.material(bsdf)
            if mat is not None:
                s["material"] = mat
        em = p.object("emitter")
        if em is not None:
            e = self._area(em)
            if e is not None:
                s["emitter"] = e
        p.done()
        return s

    def _area(self, el: Element) -> dict | None:
        kind = el.attrs.get("type", "")
        if kind != "area":
            self.note(("unsupported", "emitter", kind), el,
                      f"<emitter type=\"{kind}\"> inside a shape ({{where}}) is not supported: skipped")
            return None
        p = _Props(self, el)
        rad = p.color("radiance", None)
        p.ignore("sampling_weight")
        p.done()
        if rad is None:
            self.problem(el, "area emitter: missing radiance")
            return None
        return {"type": "area", "radiance": rad}

    def _emitter(self, el: Element) -> dict | None:
        kind = el.attrs.get("type", "")
        p = _Props(self, el)
        if kind == "point":
            pos = p.point("position", None)
            m = p.transform("to_world")
            if pos is None:
                pos = (np.array(m)[:3, 3].tolist() if m is not None else [0.0, 0.0, 0.0])
            inten = p.color("intensity", [1.0, 1.0, 1.0])
            p.ignore("sampling_weight")
            p.done()
            return {"type": "point", "position": pos, "intensity": inten}
        if kind in ("spot", "directional"):
            m = p.transform("to_world")
            mm = np.array(m) if m is not None else np.eye(4)
            axis = (mm[:3, :3] @ np.array([0.0, 0.0, 1.0])).tolist()   # both shine along local +z
            p.ignore("sampling_weight")
            if kind == "directional":
                d = p.point("direction", None)
                irr = p.color("irradiance", [1.0, 1.0, 1.0])
                p.done()
                return {"type": "directional", "direction": d if d is not None else axis, "irradiance": irr}
            inten = p.color("intensity", [1.0, 1.0, 1.0])
            cut = p.number("cutoff_angle", 20.0)
            beam = p.number("beam_width", cut * 0.75)
            p.done()
            return {"type": "spot", "position": mm[:3, 3].tolist(), "direction": axis, "intensity": inten,
                    "cutoff_angle": cut, "beam_width": beam}
        if kind == "envmap":
            fname = p.string("filename", "")
            path = (el.file.parent / fname).resolve()
            m = p.transform("to_world")
            scale = p.number("scale", 1.0)
            p.ignore("sampling_weight")
            p.done()
            if not fname or not path.is_relative_to(self.base) or not path.is_file():
                self.problem(el, f"envmap {fname[:80]!r}: missing, unreadable or outside the scene's folder")
                return None
            self.files.append(path)
            out = {"type": "envmap", "filename": str(path.relative_to(self.base)), "scale": scale}
            if m is not None:
                out["to_world"] = [list(map(float, r)) for r in np.asarray(m)]
            return out
        if kind == "constant":
            rad = p.color("radiance", [1.0, 1.0, 1.0])
            p.ignore("sampling_weight")
            p.done()
            return {"type": "constant", "radiance": rad}
        self.note(("unsupported", "emitter", kind), el, f"<emitter type=\"{kind}\"> ({{where}}) is not supported: skipped")
        return None

    def material(self, el: Element) -> str | None:
        """The name of the lightnet material a <bsdf> stands for (defined on first use)."""
        if id(el) in self.material_of:
            return self.material_of[id(el)]
        desc = self._bsdf(el)
        if desc is None:
            return None
        name = el.attrs.get("id") or f"bsdf@line{el.line}"
        while name in self.materials:
            name += "_"
        self.materials[name] = desc
        self.material_of[id(el)] = name
        return name

    def _bsdf(self, el: Element, twosided: bool = False) -> dict | None:
        kind = el.attrs.get("type", "")
        p = _Props(self, el)
        if kind == "twosided":
            inner = p.object("bsdf")
            p.done()
            if inner is None:
                self.problem(el, "twosided: needs a nested <bsdf>")
                return None
            d = self._bsdf(inner, twosided=True)
            if d is not None and d["type"] in _ONE_SIDED:
                d["twosided"] = True
            return d
        if kind in ("bumpmap", "normalmap", "mask"):
            inner = p.object("bsdf")
            p.all_used()
            if kind == "mask":
                self.note(("approx", kind), el, "mask ({where}) drawn as its nested bsdf: the opacity is ignored")
            return self._bsdf(inner, twosided) if inner is not None else {"type": "diffuse"}
        if kind == "diffuse":
            r = self._drawn_colour(p, "reflectance")
            p.done()
            return {"type": "diffuse", "reflectance": r}
        if kind in ("dielectric", "thindielectric", "roughdielectric"):
            ior = p.ior("int_ior", 1.5046) / p.ior("ext_ior", 1.000277)
            if kind == "thindielectric":
                self.note(("approx", kind), el, "thindielectric ({where}) drawn as dielectric: a solid glass boundary, "
                          "not a thin sheet (light bends where a pane would not bend it)")
            if ior < 1.0:
                self.note(("ior<1",), el, "a dielectric with int_ior below ext_ior ({where}) drawn with 1/ior "
                          "(lightnet's glass has air outside)")
                ior = 1.0 / ior
            out = {"type": "dielectric", "ior": float(min(max(ior, 1.0), 4.0))}
            if kind == "roughdielectric":
                out = {**out, "type": "roughdielectric", **self._roughness(p, el),
                       "specular_reflectance": p.color("specular_reflectance", 1.0),
                       "specular_transmittance": p.color("specular_transmittance", 1.0)}
            p.done()
            return out
        if kind in ("conductor", "roughconductor"):
            out = {"type": kind, **self._conductor_ior(p, el),
                   "specular_reflectance": p.color("specular_reflectance", 1.0)}
            if kind == "roughconductor":
                out.update(self._roughness(p, el))
            p.done()
            return out
        if kind in ("plastic", "roughplastic"):
            ior = p.ior("int_ior", 1.49) / p.ior("ext_ior", 1.000277)
            if ior < 1.0:
                self.problem(el, f"{kind}: int_ior below ext_ior is not supported")
            out = {"type": kind, "diffuse_reflectance": self._drawn_colour(p, "diffuse_reflectance"),
                   "specular_reflectance": p.color("specular_reflectance", 1.0),
                   "ior": float(min(max(ior, 1.0), 4.0)), "nonlinear": p.boolean("nonlinear", False)}
            if kind == "roughplastic":
                out.update(self._roughness(p, el))
            p.done()
            return out
        if kind == "phong":
            exponent = self._scalar(p, el, "exponent", 30.0)
            out = {"type": "phong", "diffuse_reflectance": self._drawn_colour(p, "diffuse_reflectance"),
                   "specular_reflectance": p.color("specular_reflectance", 0.2), "exponent": exponent}
            p.done()
            return out
        if kind in ("ward", "principled", "roughdiffuse"):
            key = {"principled": "base_color"}.get(kind, "diffuse_reflectance" if kind != "roughdiffuse" else "reflectance")
            r = p.color(key, 0.5)
            p.all_used()
            self.note(("approx", kind), el, f"{kind} ({{where}}) drawn as diffuse with its {key}: "
                      "the glossy part is dropped")
            return {"type": "diffuse", "reflectance": r}
        self.note(("unsupported", "bsdf", kind), el, f"<bsdf type=\"{kind}\"> ({{where}}) is not supported: "
                  "drawn as grey diffuse 0.5")
        p.all_used()
        return None

    def _scalar(self, p: "_Props", el: Element, name: str, default: float) -> float:
        """A float property; a texture there is an error naming it (textured parameters are not drawn)."""
        got = p.named.get(name)
        if got is not None and got.tag == "texture":
            p.ignore(name)
            self.problem(got, f"{el.attrs.get('type', '')}: a texture as {name} is not supported (give a float)")
            return default
        return float(p.number(name, default))

    def _roughness(self, p: "_Props", el: Element) -> dict:
        """alpha and distribution of a rough BSDF (isotropic GGX or Beckmann; Mitsuba's defaults)."""
        dist = p.string("distribution", "beckmann").lower()
        if dist not in ("ggx", "beckmann"):
            self.problem(el, f"{el.attrs.get('type', '')}: distribution {dist[:20]!r} is not supported "
                         "(ggx, beckmann)")
            dist = "beckmann"
        alpha = self._scalar(p, el, "alpha", 0.1)
        if "alpha_u" in p.named or "alpha_v" in p.named:
            au, av = self._scalar(p, el, "alpha_u", alpha), self._scalar(p, el, "alpha_v", alpha)
            if abs(au - av) > 1e-9 * max(au, av, 1e-9):
                self.problem(el, f"{el.attrs.get('type', '')}: anisotropic roughness (alpha_u {au:g} != alpha_v "
                             f"{av:g}) is not supported")
            alpha = au
        # Mitsuba 3's sample_visible picks a sampling technique: it changes the noise, not the image.
        p.ignore("sample_visible")
        return {"alpha": float(min(max(alpha, 1e-3), 1.0)), "distribution": dist}

    def _conductor_ior(self, p: "_Props", el: Element) -> dict:
        """eta and k (RGB) of a conductor: given, or Mitsuba's named material, divided by ext_eta."""
        eta = p.color("eta", None)
        k = p.color("k", None)
        name = p.string("material", "Cu" if self.dialect == "0.6" else "none")
        ext = p.ior("ext_eta", 1.0)
        if eta is None or k is None:
            if eta is not None or k is not None:
                self.problem(el, f"{el.attrs.get('type', '')}: give both eta and k (or a material)")
            ior = conductor_ior(name)
            if ior is None:
                self.problem(el, f"{el.attrs.get('type', '')}: unknown conductor material {name[:30]!r} "
                             f"(known: {', '.join(sorted(CONDUCTORS))})")
                ior = CONDUCTORS["none"]
            eta, k = list(ior[0]), list(ior[1])
        return {"eta": [float(x) / ext for x in _rgb3(eta)], "k": [float(x) / ext for x in _rgb3(k)]}

    def _drawn_colour(self, p: "_Props", name: str):
        """A diffuse colour that may be a drawn texture (bitmap, checkerboard: its YAML mapping),
        else the colour (another texture: its mean, said)."""
        got = p.named.get(name)
        if got is not None and got.tag == "texture" and got.attrs.get("type") in ("bitmap", "checkerboard"):
            p.ignore(name)   # drawn (scene/textures.py)
            return self.texture_dict(got)
        return p.color(name, 0.5)

    def texture_dict(self, el: Element) -> dict | float:
        """A ``bitmap`` or ``checkerboard`` as the scene YAML's texture (scene/textures.py draws it)."""
        kind = el.attrs.get("type", "")
        p = _Props(self, el)
        out: dict = {"type": kind}
        m = p.transform("to_uv")
        if m is None and any(k in p.named for k in ("uscale", "vscale", "uoffset", "voffset")):
            m = np.eye(4)   # Mitsuba 0.6's uv scale and offset
            m[0, 0], m[1, 1] = p.number("uscale", 1.0), p.number("vscale", 1.0)
            m[0, 3], m[1, 3] = p.number("uoffset", 0.0), p.number("voffset", 0.0)
            m = m.tolist()
        if m is not None:
            out["to_uv"] = [list(map(float, r)) for r in np.asarray(m)]
        if kind == "checkerboard":
            out["color0"], out["color1"] = p.color("color0", 0.4), p.color("color1", 0.2)
            p.done()
            return out
        fname = p.string("filename", "")
        path = (el.file.parent / fname).resolve()
        if not fname or not path.is_relative_to(self.base) or not path.is_file():
            self.problem(el, f"bitmap texture {fname[:80]!r}: missing, unreadable, above 100 megapixels "
                         "or outside the scene's folder")
            p.all_used()
            return 0.5
        self.files.append(path)
        out["filename"] = str(path.relative_to(self.base))
        out["raw"] = p.boolean("raw", False)
        filt = p.string("filter_type", "bilinear").lower()
        if filt not in ("bilinear", "nearest"):
            self.note(("texture-filter", filt), el, f"bitmap filter_type {filt[:20]!r} ({{where}}) drawn as "
                      "bilinear (no mipmaps)")
            filt = "bilinear"
        out["filter_type"] = filt
        wrap = p.string("wrap_mode", "repeat").lower()
        wu, wv = p.string("wrap_mode_u", wrap).lower(), p.string("wrap_mode_v", wrap).lower()
        wrap = wu
        if wu != wv or wrap not in ("repeat", "mirror", "clamp"):
            self.problem(el, f"bitmap wrap mode {wu[:20]!r}/{wv[:20]!r} is not supported (repeat, mirror, clamp, "
                         "the same on both axes)")
            wrap = "repeat"
        out["wrap_mode"] = wrap
        p.ignore("cache", "max_anisotropy", "format")   # storage and caching only
        p.done()
        return out

    def texture_colour(self, el: Element) -> float | list[float]:
        """A texture's mean colour: the nearest single reflectance (textures are not drawn yet)."""
        kind = el.attrs.get("type", "")
        p = _Props(self, el)
        if kind == "bitmap":
            fname = p.string("filename", "")
            raw = p.boolean("raw", False)  # Mitsuba 3: the stored values are linear already
            p.all_used()
            mean = _image_mean(el.file.parent / fname, self.base, srgb=not raw)
            if mean is None:
                # An error, as in Mitsuba: drawn grey it would be a plausible wrong picture (and a
                # copy of the scene without its textures would render differently from the original).
                self.problem(el, f"bitmap texture {fname[:80]!r}: missing, unreadable, above 100 megapixels "
                             "or outside the scene's folder")
                return 0.5
            self.files.append((el.file.parent / fname).resolve())
            self.note(("texture",), el, "bitmap texture ({where}) drawn as its mean colour: textures are not "
                      "drawn yet")
            return [float(min(max(x, 0.0), 1.0)) for x in mean]
        p.all_used()
        self.note(("texture", kind), el, f"<texture type=\"{kind}\"> ({{where}}) drawn as grey 0.5")
        return 0.5


class _Props:
    """The properties and nested objects of one element, by snake-case name; reports what is left
    unread by ``done``."""

    def __init__(self, conv: _Converter, el: Element):
        self.conv, self.el = conv, el
        self.named: dict[str, Element] = {}
        self.anonymous: list[Element] = []
        self.used: set[str] = set()
        for c in el.children:
            if c.tag not in _PROPERTY_TAGS and c.tag not in _OBJECT_TAGS:
                conv.note(("unknown-tag", c.tag), c, f"<{c.tag}> ({{where}}) is not a Mitsuba property or object: skipped")
                continue
            name = c.attrs.get("name")   # a <ref>'s own name, not its target's
            if c.tag == "ref":
                target = conv.ids.get(c.attrs.get("id", ""))
                if target is None:
                    conv.problem(c, f"<ref id=\"{c.attrs.get('id', '')}\">: no object with that id")
                    continue
                c = target
            if name:
                self.named[snake(name)] = c
            else:
                self.anonymous.append(c)

    def _get(self, name: str) -> Element | None:
        self.used.add(name)
        return self.named.get(name)

    def ignore(self, *names: str) -> None:
        self.used.update(names)

    def all_used(self) -> None:
        self.used.update(self.named)
        self.anonymous = []

    def object(self, tag: str) -> Element | None:
        """The nested (or referenced) object of this kind: by name (``bsdf``) or the first unnamed."""
        el = self._get(tag)
        if el is not None and el.tag == tag:
            return el
        for i, a in enumerate(self.anonymous):
            if a.tag == tag:
                return self.anonymous.pop(i)
        return None

    def number(self, name: str, default):
        el = self._get(name)
        if el is None:
            return default
        v = self.conv.numbers(el, el.attrs.get("value"), 1)
        return v[0] if v else default

    def string(self, name: str, default):
        el = self._get(name)
        return default if el is None else el.attrs.get("value", default)

    def boolean(self, name: str, default: bool) -> bool:
        el = self._get(name)
        if el is None:
            return default
        v = el.attrs.get("value", "").lower()
        if v not in ("true", "false"):
            self.conv.problem(el, f"<boolean name=\"{name}\">: expected true or false, got {v[:20]!r}")
        return v == "true"

    def point(self, name: str, default):
        el = self._get(name)
        return default if el is None else self.conv.xyz(el) or default

    def color(self, name: str, default):
        el = self._get(name)
        if el is None:
            return default
        if el.tag in ("float", "integer"):
            v = self.conv.numbers(el, el.attrs.get("value"), 1)
            return [v[0]] * 3 if v else default
        if el.tag in ("texture",):
            return _rgb3(self.conv.texture_colour(el))
        c = self.conv.color(el)
        return c if c is not None else default

    def ior(self, name: str, default: float) -> float:
        el = self._get(name)
        if el is None:
            return default
        v = el.attrs.get("value", "")
        if el.tag == "string":
            if v.lower() not in _IOR:
                self.conv.problem(el, f"{name}: unknown IOR name {v[:30]!r} (known: {', '.join(sorted(_IOR))})")
                return default
            return _IOR[v.lower()]
        n = self.conv.numbers(el, v, 1)
        return n[0] if n and n[0] > 0 else default

    def transform(self, name: str):
        el = self._get(name)
        return None if el is None else self.conv.transform(el)

    def done(self) -> None:
        """Report properties and objects this element carries that nothing read."""
        for n in sorted(set(self.named) - self.used):
            c = self.named[n]
            self.conv.note(("ignored", self.el.tag, self.el.attrs.get("type"), n), c,
                           f"{self.el.tag}{_type_attr(self.el)} property {n!r} ({{where}}) is not supported: ignored")
        for c in self.anonymous:
            self.conv.note(("ignored-object", self.el.tag, c.tag, c.attrs.get("type")), c,
                           f"<{c.tag}{_type_attr(c)}> inside <{self.el.tag}> ({{where}}) is not supported: ignored")


def _type_attr(el: Element) -> str:
    t = el.attrs.get("type")
    return f" type=\"{t}\"" if t else ""


def _rgb3(v) -> list[float]:
    return [float(v)] * 3 if isinstance(v, (int, float)) else [float(x) for x in v]


def _srgb_to_linear(x: float) -> float:
    return x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _image_mean(path: Path, base: Path, srgb: bool = True) -> list[float] | None:
    """Mean linear RGB of an image, sRGB-decoded unless ``srgb`` is false (read small: a JPEG
    decodes at reduced size)."""
    try:
        p = path.resolve()
        if not p.is_relative_to(base) or not p.is_file():
            return None
        from PIL import Image

        with Image.open(p) as im:
            if im.width * im.height > 100_000_000:  # decoding would take GBs; PIL itself refuses 179M
                return None
            im.draft("RGB", (64, 64))
            im = im.convert("RGB")
            im.thumbnail((64, 64))
            a = np.asarray(im, dtype=np.float64) / 255.0
    except Exception:  # PIL raises many kinds for broken images; the caller says so
        return None
    lin = np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4) if srgb else a
    return lin.reshape(-1, 3).mean(axis=0).tolist()
