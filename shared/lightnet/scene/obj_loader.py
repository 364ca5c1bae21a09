"""Wavefront OBJ (and its MTL materials) read right, with the face lists parsed in vectorized numpy.

Why not trimesh: it resolves negative (relative) indices against the file's final vertex count
(trimesh issue #2364), so a file written by exporters that use them loads with the right triangle
count and collapsed geometry: a plausible wrong picture. Here a negative index counts back from
the vertices read *before* its face line, as the format says (and pbrt and Blender do).

Read: ``v`` (3 numbers, or 4 with w or 6 with a colour: the extras ignored), ``vt`` (1 to 3),
``vn`` (3) -- another count is an error naming the line --, ``f`` with ``a``, ``a/b``, ``a//c`` or
``a/b/c`` references, mixed freely (quads and n-gons fan-triangulated), ``o``/``g`` (faces stay in
one mesh; groups only name), ``usemtl``/``mtllib``. Lines of other kinds (``l``, ``p``, curves)
are counted and named in one warning.
"""

from __future__ import annotations

import warnings as pywarnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_V, _VT, _VN, _F, _USEMTL, _MTLLIB, _GROUP, _SKIP, _OTHER = range(9)
_HEADS = {b"v": _V, b"vt": _VT, b"vn": _VN, b"f": _F, b"usemtl": _USEMTL, b"mtllib": _MTLLIB,
          b"o": _GROUP, b"g": _GROUP, b"s": _SKIP, b"#": _SKIP, b"": _SKIP}


@dataclass
class ObjMesh:
    """Triangles of one OBJ file, before any to_world.

    ``faces`` index ``vertices``; ``uv_index``/``normal_index`` index ``uvs``/``normals`` per
    corner, -1 where the face gave none. ``face_material`` indexes ``material_names`` (-1: no
    ``usemtl`` before the face)."""

    vertices: np.ndarray                      # (V,3) float64
    faces: np.ndarray                         # (T,3) int64
    uvs: np.ndarray                           # (VT,2)
    normals: np.ndarray                       # (VN,3)
    uv_index: np.ndarray                      # (T,3) int64, -1 = none
    normal_index: np.ndarray                  # (T,3) int64, -1 = none
    face_material: np.ndarray                 # (T,) int32, -1 = none
    material_names: list[str]
    mtllibs: list[str]
    groups: list[str]
    warnings: list[str] = field(default_factory=list)

    def triangles(self) -> np.ndarray:
        return self.vertices[self.faces]


def read_obj(path: str | Path, max_bytes: int | None = None) -> ObjMesh:
    """Parse an OBJ file; raises ValueError naming the line and the problem."""
    path = Path(path)
    with open(path, "rb") as f:
        data = f.read() if max_bytes is None else f.read(max_bytes + 1)
    if max_bytes is not None and len(data) > max_bytes:
        raise ValueError(f"above the {max_bytes} byte limit for meshes")
    return parse_obj(data)


def parse_obj(data: bytes) -> ObjMesh:
    """Parse OBJ text given as bytes (see the module docstring for what is read)."""
    if b"\0" in data[:4096]:
        raise ValueError("not an OBJ text file (binary data)")
    data = data.replace(b"\\\r\n", b" ").replace(b"\\\n", b" ").replace(b"\t", b" ").replace(b"\r", b"")
    lines = [ln.strip() for ln in data.split(b"\n")]
    heads = [ln.split(b" ", 1)[0] for ln in lines]
    kind = np.array([_HEADS.get(h, _SKIP if h[:1] == b"#" else _OTHER) for h in heads], dtype=np.int8)
    warnings = []
    other = np.nonzero(kind == _OTHER)[0]
    if len(other):
        names = sorted({heads[i].decode("utf-8", "replace")[:20] for i in other})
        warnings.append(f"ignored {len(other)} OBJ lines of kind {', '.join(names[:8])} (first at line {other[0] + 1})")

    verts = _numbers(lines, np.nonzero(kind == _V)[0], 3, "v")
    uvs = _numbers(lines, np.nonzero(kind == _VT)[0], 2, "vt")
    nrms = _numbers(lines, np.nonzero(kind == _VN)[0], 3, "vn")
    face_lines = np.nonzero(kind == _F)[0]
    if len(face_lines) == 0:
        raise ValueError("no faces ('f' lines)")
    # Vertices read before each face line: what its negative indices count back from.
    before = {k: np.cumsum(kind == k)[face_lines] for k in (_V, _VT, _VN)}
    refs, face_of_ref, line_of_bad = _face_refs(lines, face_lines)
    if line_of_bad is not None:
        raise ValueError(f"line {line_of_bad + 1}: a face reference must be a, a/b, a//c or a/b/c "
                         f"(integers), got {lines[line_of_bad][:60].decode('utf-8', 'replace')!r}")
    counts = np.bincount(face_of_ref, minlength=len(face_lines))
    if (counts < 3).any():
        i = face_lines[np.argmax(counts < 3)]
        raise ValueError(f"line {i + 1}: a face needs at least 3 vertices")
    resolved = []
    for col, k, total, name in ((0, _V, len(verts), "vertex"), (1, _VT, len(uvs), "texture coordinate"),
                                (2, _VN, len(nrms), "normal")):
        idx, present = refs[:, col], refs[:, col + 3].astype(bool)
        avail = before[k][face_of_ref]
        out = np.where(idx < 0, idx + avail, idx - 1)
        bad = present & ((idx == 0) | (out < 0) | (out >= total))
        if col == 0:
            bad |= ~present
        if bad.any():
            j = int(np.argmax(bad))
            line = face_lines[face_of_ref[j]]
            what = "missing" if not present[j] else (
                f"{int(idx[j])} is out of range ({int(avail[j])} read before this line, {total} in the file)")
            raise ValueError(f"line {line + 1}: {name} index {what}")
        resolved.append(np.where(present, out, -1))

    # Fan triangulation: corner 0 with corners j, j+1 of each face.
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = counts - 2
    tri_face = np.repeat(np.arange(len(counts)), ntri)
    j = np.arange(len(tri_face)) - np.repeat(np.cumsum(ntri) - ntri, ntri) + 1
    corners = np.stack([starts[tri_face], starts[tri_face] + j, starts[tri_face] + j + 1], axis=1)
    faces, uv_index, normal_index = (r[corners] for r in resolved)

    material_names, face_material = _face_materials(lines, kind, face_lines, tri_face)
    mtllibs = [n for i in np.nonzero(kind == _MTLLIB)[0] for n in _rest(lines[i]).split()]
    groups = list(dict.fromkeys(_rest(lines[i]) for i in np.nonzero(kind == _GROUP)[0]))
    if not np.isfinite(verts).all():
        raise ValueError("NaN or infinite vertex coordinates")
    return ObjMesh(verts, faces, uvs, nrms, uv_index, normal_index, face_material, material_names,
                   mtllibs, groups, warnings)


def _rest(line: bytes) -> str:
    parts = line.split(b" ", 1)
    return parts[1].strip().decode("utf-8", "replace") if len(parts) > 1 else ""


# How many numbers each kind of line may hold: ``v x y z`` (or with ``w``, or ``r g b``),
# ``vt u [v [w]]``, ``vn x y z``. Anything else is an error naming the line: a lenient count lets one
# short line shift every later vertex along by a number (a plausible wrong mesh).
_ALLOWED = {"v": (3, 4, 6), "vt": (1, 2, 3), "vn": (3,)}
_NEEDS = {"v": "3 numbers (4 with w, 6 with a colour)", "vt": "1 to 3 numbers", "vn": "3 numbers"}


def _numbers(lines: list[bytes], idx: np.ndarray, width: int, name: str) -> np.ndarray:
    """The first ``width`` numbers of each given line; a 1-number ``vt`` leaves v = 0."""
    if len(idx) == 0:
        return np.zeros((0, width))
    bodies = [lines[i][len(name):] for i in idx]
    text = b"\n".join(bodies) + b"\n"
    counts = _tokens_per_line(text, len(idx))
    bad = ~np.isin(counts, _ALLOWED[name])
    if bad.any():
        _bad_line(lines, idx[int(np.argmax(bad))], name)
    flat = _c_numbers(text, np.float64)
    if len(flat) != counts.sum():  # a word numpy's C reader cannot read: name it, or read it as Python does
        vals = []
        for i, b in zip(idx, bodies):
            try:
                vals.extend(float(x) for x in b.split())
            except ValueError:
                _bad_line(lines, i, name)
        flat = np.array(vals)
    if (counts == counts[0]).all():  # the common file: every line alike
        return flat.reshape(len(idx), counts[0])[:, :width].copy() if counts[0] >= width else \
            np.pad(flat.reshape(len(idx), counts[0]), ((0, 0), (0, width - counts[0])))
    out = np.zeros((len(idx), width))
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    for c in range(width):
        has = counts > c
        out[has, c] = flat[start[has] + c]
    return out


def _c_numbers(text: bytes, dtype) -> np.ndarray:
    """Numbers parsed by numpy's C reader (the separator matches newlines too). It stops at a word it
    cannot read: the callers detect the short result by counting."""
    with pywarnings.catch_warnings():
        pywarnings.simplefilter("ignore")
        try:
            return np.fromstring(text, dtype=dtype, sep=" ")
        except ValueError:  # what the short read is when warnings are errors
            return np.zeros(0, dtype=dtype)


def _words(c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per character of newline-ended text (as uint8): is it white space, does a word start there,
    and the number of its line."""
    newline = c == 10
    space = (c == 32) | newline
    return space, ~space & np.concatenate([[True], space[:-1]]), np.cumsum(newline) - newline


def _tokens_per_line(text: bytes, n_lines: int) -> np.ndarray:
    """Whitespace-separated words on each newline-ended line of ``text``."""
    _, start, line = _words(np.frombuffer(text, dtype=np.uint8))
    return np.bincount(line[start], minlength=n_lines)


def _bad_line(lines: list[bytes], i: int, name: str):
    raise ValueError(f"line {i + 1}: '{name}' needs {_NEEDS[name]}, got "
                     f"{lines[i][:60].decode('utf-8', 'replace')!r}")


def _face_refs(lines: list[bytes], face_lines: np.ndarray):
    """Parse every face reference at once from the bytes of all face lines.

    Returns (refs (R,6): v, vt, vn indices then 0/1 presence flags; face index per reference;
    the first malformed line or None). Works on the characters as a uint8 array: a reference's
    field number is the count of slashes since its start, its value the digits of that field."""
    text = b"\n".join(lines[i][1:] for i in face_lines) + b"\n"
    c = np.frombuffer(text, dtype=np.uint8)
    fast = _uniform_face_refs(text, c)
    if fast is not None:
        return fast[0], fast[1], None
    space, start, face_id = _words(c)   # face_id: the face line of each character
    slash = c == 47
    minus = c == 45
    digit = (c >= 48) & (c <= 57)
    ok = space | slash | minus | digit
    if not ok.all():
        return None, None, int(face_lines[face_id[np.argmax(~ok)]])
    ref_id = np.cumsum(start) - 1
    n_refs = int(start.sum())
    slash_cum = np.cumsum(slash)
    slash_at_start = (slash_cum - slash)[start]
    inside = ~space
    fld = np.zeros(len(c), dtype=np.int64)
    fld[inside] = slash_cum[inside] - slash_at_start[ref_id[inside]]
    fld[slash] -= 1  # a slash belongs to the field it ends
    key = ref_id * 3 + fld
    bad_field = inside & (fld > 2)
    # A minus sign must lead its field: preceded by a separator.
    prev_sep = np.concatenate([[True], (space | slash)[:-1]])
    next_digit = np.concatenate([digit[1:], [False]])
    bad_minus = minus & ~(prev_sep & next_digit)
    if bad_field.any() or bad_minus.any():
        return None, None, int(face_lines[face_id[np.argmax(bad_field | bad_minus)]])
    dkey = key[digit]
    nkeys = 3 * n_refs
    ndig = np.bincount(dkey, minlength=nkeys)
    if ndig.max(initial=0) > 15:
        first = int(np.argmax(ndig > 15)) // 3
        return None, None, int(face_lines[face_id[np.nonzero(start)[0][first]]])
    # Place value of each digit: how many digits of its field follow it.
    dig_cum = np.cumsum(digit)[digit]  # 1-based rank of each digit among all digits
    field_end = np.cumsum(ndig)        # rank of the last digit of each field
    power = field_end[dkey] - dig_cum
    value = np.bincount(dkey, weights=(c[digit] - 48) * 10.0 ** power, minlength=nkeys)
    neg = np.bincount(key[minus], minlength=nkeys) > 0
    value = np.where(neg, -value, value).astype(np.int64).reshape(-1, 3)
    present = (ndig > 0).reshape(-1, 3)
    # A field that is only "-" has no digits: it is malformed, not absent.
    if (neg & (ndig == 0)).any():
        first = int(np.argmax(neg & (ndig == 0))) // 3
        return None, None, int(face_lines[face_id[np.nonzero(start)[0][first]]])
    face_of_ref = face_id[start]
    return np.concatenate([value, present.astype(np.int64)], axis=1), face_of_ref, None


def _uniform_face_refs(text: bytes, c: np.ndarray):
    """The common files, where every reference has the same form (``a``, ``a/b``, ``a//c`` or
    ``a/b/c``): parsed by numpy's C integer reader. None when the form varies or anything is
    unusual; the general parser then reads it (and names the bad line, if any)."""
    if text.translate(None, b"0123456789-/ \n"):
        return None
    _, start, line = _words(c)
    n_refs = int(np.count_nonzero(start))
    # The form must be the same for EVERY reference, not only on average over the file: totals
    # alone pass ``1/1/1 2/2/2 3/3/3`` + ``4 5 6`` as ``a/b`` and pair up the wrong numbers.
    ref_id = np.cumsum(start) - 1
    slash = c == 47
    double = slash & np.concatenate([slash[1:], [False]])
    slashes = np.bincount(ref_id[slash], minlength=n_refs)
    doubles = np.bincount(ref_id[double], minlength=n_refs)
    if n_refs == 0 or (slashes != slashes[0]).any() or (doubles != doubles[0]).any():
        return None
    form = (int(slashes[0]), int(doubles[0]))
    if form == (0, 0):
        fields, present, flat = 1, (1, 0, 0), text
    elif form == (1, 0):
        fields, present, flat = 2, (1, 1, 0), text.replace(b"/", b" ")
    elif form == (2, 1):
        fields, present, flat = 2, (1, 0, 1), text.replace(b"//", b" ")
    elif form == (2, 0):
        fields, present, flat = 3, (1, 1, 1), text.replace(b"/", b" ")
    else:
        return None
    vals = _c_numbers(flat, np.int64)
    if len(vals) != fields * n_refs:
        return None
    vals = vals.reshape(n_refs, fields)
    refs = np.zeros((n_refs, 6), dtype=np.int64)
    cols = [k for k in range(3) if present[k]]
    refs[:, cols] = vals
    refs[:, [3 + k for k in cols]] = 1
    return refs, line[start]


def _face_materials(lines, kind, face_lines, tri_face):
    """The ``usemtl`` in force at each triangle (-1 before any)."""
    use = np.nonzero(kind == _USEMTL)[0]
    if len(use) == 0:
        return [], np.full(len(tri_face), -1, dtype=np.int32)
    names = [_rest(lines[i]) for i in use]
    uniq = list(dict.fromkeys(names))
    code = np.array([uniq.index(n) for n in names], dtype=np.int32)
    which = np.searchsorted(use, face_lines) - 1  # last usemtl line before each face line
    per_face = np.where(which >= 0, code[np.maximum(which, 0)], -1).astype(np.int32)
    return uniq, per_face[tri_face]


@dataclass
class MtlMaterial:
    """One MTL material as lightnet will use it (``kind``: diffuse, phong, mirror or dielectric)."""

    name: str
    kind: str = "diffuse"
    kd: np.ndarray = field(default_factory=lambda: np.full(3, 0.5))
    ks: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ns: float = 30.0   # Mitsuba 0.6's phong exponent default where Ns is absent
    ke: np.ndarray | None = None
    ior: float = 1.5
    map_kd: str | None = None
    approximated: str | None = None  # why this is only close to what the file asks

    def note(self, what: str) -> None:
        """Add ``what`` to ``approximated`` ("; " between notes)."""
        self.approximated = f"{self.approximated}; {what}" if self.approximated else what


def read_mtl(path: Path, max_bytes: int = 4 << 20) -> dict[str, MtlMaterial]:
    """MTL materials: Kd (clamped to [0,1]), map_Kd, Ke as emission, illum 3/5 as mirror and 4/6/7
    as glass of IOR Ni; a transparent diffuse (``d`` below 1 or ``Tr`` above 0) with ``Ni`` drawn
    as clear glass, without ``Ni`` drawn opaque; a nonzero Ks (illum 2 or none) makes it phong
    with exponent Ns, as Mitsuba 0.6's OBJ importer does (kd + ks scaled down to 1 where above);
    everything else diffuse. map_d and map_bump are read but not drawn yet (said). What is only
    close to the file is kept in ``approximated`` (said in the loader's one warning per file)."""
    with open(path, "rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise ValueError(f"{path.name}: above the {max_bytes} byte limit for MTL files")
    out: dict[str, MtlMaterial] = {}
    cur: MtlMaterial | None = None
    illum: dict[str, int] = {}
    has_ni: set[str] = set()
    opacity: dict[tuple[str, str], tuple[float, str]] = {}  # (material, d|tr) -> opacity, its line
    for raw in data.decode("utf-8", "replace").splitlines():
        parts = raw.strip().split()
        if not parts or parts[0].startswith("#"):
            continue
        key, args = parts[0].lower(), parts[1:]
        if key == "newmtl":
            cur = out[" ".join(args)] = MtlMaterial(" ".join(args))
            continue
        if cur is None:
            continue
        try:
            if key == "kd":
                cur.kd = _rgb(args)
            elif key == "ks":
                cur.ks = _rgb(args)
            elif key == "ns":
                cur.ns = float(args[0])
                if not 0.0 <= cur.ns <= 1e6:
                    raise ValueError
            elif key in ("map_d", "map_bump", "bump") and args:
                cur.note(f"{key} {args[-1]} not drawn yet (textures are not drawn)")
            elif key == "ke":
                cur.ke = _rgb(args)
            elif key == "ni":
                cur.ior = float(args[0])
                has_ni.add(cur.name)
            elif key in ("d", "tr"):
                # d is opacity, Tr its complement; "-halo" (a d option) comes before the number.
                v = float(args[-1])
                if not 0.0 <= v <= 1.0:
                    raise ValueError
                opacity[cur.name, key] = (v if key == "d" else 1.0 - v, " ".join(parts[:1] + args))
            elif key == "illum":
                illum[cur.name] = int(float(args[0]))
            elif key == "map_kd" and args:
                cur.map_kd = args[-1]  # options such as -s come first; the file name is last
        except (ValueError, IndexError):
            raise ValueError(f"{path.name}: material {cur.name!r}: cannot read {raw.strip()[:60]!r}") from None
    for m in out.values():
        il = illum.get(m.name, 2)
        # d is the standard; some exporters write Tr inverted, so where both are given d wins.
        d, said = opacity.get((m.name, "d")) or opacity.get((m.name, "tr")) or (1.0, "")
        clear_glass = d < 1.0 and il in (0, 1, 2) and m.name in has_ni
        if il in (3, 5):
            m.kind = "mirror"
        elif il in (4, 6, 7) or clear_glass:
            m.kind = "dielectric"
            m.ior = min(m.ior, 4.0) if m.ior > 1 else 1.5   # no Ni (or Ni <= 1, no refraction): glass
            if clear_glass:
                m.note(f"{said} with Ni drawn as clear glass of IOR {m.ior:g}: partial transparency is not drawn")
        elif il == 2 and m.ks.max() > 0:
            m.kind = "phong"
            m.kd, m.ks = np.minimum(m.kd, 1.0), np.minimum(m.ks, 1.0)
            total = float((m.kd + m.ks).max())
            if total > 1.0:
                m.note(f"Kd + Ks {(m.kd + m.ks).round(4).tolist()} above 1 scaled down to 1 (energy)")
                m.kd, m.ks = m.kd / total, m.ks / total
            if m.map_kd:
                m.note(f"texture {m.map_kd} not drawn (its Kd {m.kd.tolist()} is used)")
        elif il not in (0, 1, 2):
            m.note(f"illum {il} drawn as diffuse")
        if d < 1.0 and m.kind != "dielectric":
            m.note(f"{said} transparency ignored"
                   + (" (no Ni to make it glass)" if m.kind == "diffuse" and m.name not in has_ni else "")
                   + ": drawn opaque")
        if m.kind == "diffuse" and (m.kd > 1).any():
            m.note(f"Kd {m.kd.tolist()} above 1 clamped")
            m.kd = np.minimum(m.kd, 1.0)
        if m.kind == "diffuse" and m.map_kd:
            m.note(f"texture {m.map_kd} not drawn (its Kd {m.kd.tolist()} is used)")
    return out


def _rgb(args: list[str]) -> np.ndarray:
    vals = [float(a) for a in args[:3]]
    if len(vals) == 1:
        vals *= 3
    if len(vals) != 3 or not np.isfinite(vals).all() or min(vals) < 0:
        raise ValueError
    return np.array(vals)
