"""Wavefront OBJ (and its MTL materials) read right, streamed: the file is parsed a few MB at a time
by one numba kernel into growing numpy arrays, never held whole or as Python objects per line.

Why not trimesh: it resolves negative (relative) indices against the file's final vertex count
(trimesh issue #2364), so a file written by exporters that use them loads with the right triangle
count and collapsed geometry: a plausible wrong picture. Here a negative index counts back from
the vertices read *before* its face line, as the format says (and pbrt and Blender do).

Read: ``v`` (3 numbers, or 4 with w or 6 with a colour: the extras ignored), ``vt`` (1 to 3),
``vn`` (3) -- another count is an error naming the line --, ``f`` with ``a``, ``a/b``, ``a//c`` or
``a/b/c`` references, mixed freely (quads and n-gons fan-triangulated), ``o``/``g`` (faces stay in
one mesh; groups only name), ``usemtl``/``mtllib``. ``#`` starts a comment anywhere on a data line
(``v``, ``vt``, ``vn``, ``f``); on a name line (``usemtl``, ``mtllib``, ``o``, ``g``) where it
follows white space, so ``usemtl mat#2`` keeps its name. ``mtllib`` takes the rest of its line as
one file name where that file exists beside the OBJ, else the white-space separated names the
format specifies. A line ending in a backslash continues on the next. Lines of other kinds
(``l``, ``p``, curves) are counted and named in one warning. Errors name the (physical) line.

Numbers come out bit for bit as numpy's and Python's correctly rounded readers give them: a
decimal whose digits make an integer up to 2**53 and whose exponent is within +-22 is that exact
integer times or divided by an exact power of ten, one IEEE rounding (Clinger's fast path); the
others (17 significant digits, large exponents, ``inf``/``nan``) are collected per chunk and read
by ``np.fromstring``. Memory: the arrays (sized from the file, trimmed in place) and one buffer.
"""

from __future__ import annotations

import io
import os
import re
import warnings as pywarnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..sampling.jit import jit, jit_inline

# Bytes parsed per kernel call: a bounded buffer (the peak memory of a read is its arrays plus
# this), large enough that the per-call Python work (a few array checks) is noise.
_CHUNK = 8 << 20
# A line longer than the buffer doubles it, up to the mesh byte limit the caller enforces.
_SLOW_BYTES = 1 << 16   # numbers left to np.fromstring, flushed when full (then doubled for one long line)
_EVENTS = 4096          # name lines (usemtl, mtllib, o, g, unknown kinds) per flush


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
    """Parse an OBJ file, streamed; raises ValueError naming the line and the problem."""
    path = Path(path)
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if max_bytes is not None and size > max_bytes:
            raise ValueError(f"above the {max_bytes} byte limit for meshes")
        return _parse(f, size, lambda: open(path, "rb"), path.parent, max_bytes)


def parse_obj(data: bytes, folder: Path | None = None) -> ObjMesh:
    """Parse OBJ text given as bytes (see the module docstring for what is read). ``folder``: where
    ``mtllib`` names are looked up (None: they are split at white space, as the format says)."""
    return _parse(io.BytesIO(data), len(data), lambda: io.BytesIO(data), folder, None)


def mtllib_names(rest: str, folder: Path | None) -> list[str]:
    """The MTL files one ``mtllib`` line names: the whole rest of the line where a file of that
    name exists in ``folder`` (a name with spaces), else its white-space separated words."""
    rest = rest.strip()
    if folder is not None and rest:
        try:
            if (folder / rest).is_file():
                return [rest]
        except (OSError, ValueError):  # a name the file system cannot hold: not that file
            pass
    return rest.split()


def read_mtllibs(path: Path, max_bytes: int | None = None) -> list[str]:
    """The MTL file names an OBJ's ``mtllib`` lines give (resolved as ``read_obj`` does), read
    without parsing the geometry: the file is scanned a chunk at a time."""
    found, tail, seen = [], b"", 0
    line_re = re.compile(rb"^[ \t]*mtllib[ \t]+([^\r\n]*)", re.M)
    with open(path, "rb") as f:
        while True:
            block = f.read(_CHUNK if max_bytes is None else max(0, min(_CHUNK, max_bytes - seen)))
            seen += len(block)
            text = tail + block
            cut = text.rfind(b"\n") + 1 if block else len(text)
            for m in line_re.finditer(text, 0, cut):
                found.append(_name(m.group(1)))
            tail = text[cut:]
            if not block:
                break
    return [n for rest in found for n in mtllib_names(rest, path.parent)]


_COMMENT = re.compile(rb"(?:^|(?<=[ \t\r\n\x0b\x0c]))#")


def _name(raw: bytes) -> str:
    """The text of a name line after its keyword: a comment (``#`` after white space) cut off."""
    raw = raw.replace(b"\\\r\n", b" ").replace(b"\\\n", b" ")
    comment = _COMMENT.search(raw)
    return (raw[:comment.start()] if comment else raw).strip().decode("utf-8", "replace")


# --- the kernel -------------------------------------------------------------------------------

# Slots of the kernel's state (an int64 array it reads and writes back at each return).
(_S_POS, _S_LINE, _S_NV, _S_NVT, _S_NVN, _S_NTRI, _S_NEV, _S_NSB, _S_NSLOW, _S_CODE, _S_ELINE,
 _S_ESTART, _S_NOTHER, _S_FIRSTOTHER, _S_STOP, _S_HEADLEN, _NSTATE) = range(17)
# What a call ended with: the chunk done; an array full (which: _S_CODE) -- resume at _S_POS, a
# line start --; a bad line (_S_CODE, _S_ELINE, _S_ESTART); the line of triangle _S_STOP found.
_DONE, _FULL, _ERROR, _STOP = range(4)
_FULL_V, _FULL_VT, _FULL_VN, _FULL_TRI, _FULL_EVENTS, _FULL_SLOW = range(1, 7)
_ERR_REF, _ERR_FEW, _ERR_V, _ERR_VT, _ERR_VN = range(1, 6)
# Name lines the kernel leaves to Python, as (kind, line, start, end, triangles before) rows.
_E_USEMTL, _E_MTLLIB, _E_GROUP, _E_OTHER = range(1, 5)
# A resolved index that cannot be right (0, or negative past the first vertex): above any count.
_BAD = 1 << 62
_P10 = np.array([float(10 ** k) for k in range(23)])  # exact in float64 up to 1e22
_TWO53 = 1 << 53
# Which counts of numbers a v / vt / vn line may have, as bit masks.
_ALLOW_V, _ALLOW_VT, _ALLOW_VN = (1 << 3) | (1 << 4) | (1 << 6), (1 << 1) | (1 << 2) | (1 << 3), 1 << 3
_HEAD_KEEP = 20  # bytes of an unknown line kind kept for the warning


@jit_inline
def _space(c):
    return c == 32 or c == 9 or c == 13 or c == 11 or c == 12


@jit_inline
def _ws(buf, i, line):
    """Skip white space and backslash-newline continuations (counting the lines they end)."""
    while True:
        c = buf[i]
        if c == 32:
            i += 1
        elif c > 32 and c != 92:  # the usual case first: a word starts here
            return i, line
        elif _space(c):
            i += 1
        elif c == 92 and buf[i + 1] == 10:
            i += 2
            line += 1
        elif c == 92 and buf[i + 1] == 13 and buf[i + 2] == 10:
            i += 3
            line += 1
        else:
            return i, line


@jit_inline
def _ends_token(buf, i):
    c = buf[i]
    if _space(c) or c == 10 or c == 35:
        return True
    return c == 92 and (buf[i + 1] == 10 or (buf[i + 1] == 13 and buf[i + 2] == 10))


@jit_inline
def _eol(buf, i, line):
    """The newline that ends the logical line at ``i`` (continued lines counted)."""
    while True:
        if buf[i] == 10:
            j = i - 1
            if j >= 0 and buf[j] == 13:
                j -= 1
            if j >= 0 and buf[j] == 92:
                line += 1
                i += 1
                continue
            return i, line
        i += 1


@jit_inline
def _word(buf, i):
    """End of a run of ASCII letters at ``i``, and whether it spells inf, infinity or nan."""
    s = i
    while (buf[i] | 32) >= 97 and (buf[i] | 32) <= 122:
        i += 1
    n = i - s
    a = buf[s] | 32
    if n == 3 and a == 105 and (buf[s + 1] | 32) == 110 and (buf[s + 2] | 32) == 102:
        return i, True
    if n == 3 and a == 110 and (buf[s + 1] | 32) == 97 and (buf[s + 2] | 32) == 110:
        return i, True
    if n == 8 and a == 105:
        ok = True
        for k, ch in enumerate((110, 102, 105, 110, 105, 116, 121)):  # "nfinity"
            if (buf[s + 1 + k] | 32) != ch:
                ok = False
        return i, ok
    return i, False


@jit_inline
def _number(buf, i):
    """``_number_any`` with a short path first for the common ``-0.123456``: at most 18 digits, no
    exponent (the digits then fit an int64, leading zeros included)."""
    s = i
    c = buf[i]
    neg = c == 45
    if neg:
        i += 1
        c = buf[i]
    w = np.int64(0)
    d0 = i
    while c >= 48 and c <= 57:
        w = w * 10 + (np.int64(c) - 48)
        i += 1
        c = buf[i]
    nd = i - d0
    frac = 0
    if c == 46:
        i += 1
        f0 = i
        c = buf[i]
        while c >= 48 and c <= 57:
            w = w * 10 + (np.int64(c) - 48)
            i += 1
            c = buf[i]
        frac = i - f0
        nd += frac
    if nd == 0 or nd > 18 or c == 101 or c == 69 or w > _TWO53 or frac > 22:
        return _number_any(buf, s)
    v = float(w) / _P10[frac]
    if c != 32 and c != 10 and not _ends_token(buf, i):  # "1.5x": not a number
        return 0.0, i, 2
    return (-v if neg else v), i, 0


@jit  # not inlined: rare, and the hot loops stay small
def _number_any(buf, i):
    """A decimal at ``i``: (value, end, how) with how 0 exact here, 1 valid but left to
    np.fromstring (more digits than float64 holds exactly, an exponent past 1e22, inf, nan), 2 not
    a number (or not followed by a separator). Exact: w * 10**e with w <= 2**53 and |e| <= 22
    takes one IEEE rounding (Clinger's fast path)."""
    v, i, how = _decimal(buf, i)
    if how != 2 and not _ends_token(buf, i):
        how = 2
    return v, i, how


@jit_inline
def _decimal(buf, i):
    """``_number_any`` without the separator check."""
    neg = False
    c = buf[i]
    if c == 45:
        neg = True
        i += 1
    elif c == 43:
        i += 1
    w = np.int64(0)
    nd = 0
    e = 0
    seen = False
    inexact = False
    c = buf[i]
    while c >= 48 and c <= 57:
        seen = True
        d = np.int64(c) - 48
        if w == 0 and d == 0:
            pass
        elif nd < 18:
            w = w * 10 + d
            nd += 1
        else:
            e += 1
            if d != 0:
                inexact = True
        i += 1
        c = buf[i]
    if c == 46:
        i += 1
        c = buf[i]
        while c >= 48 and c <= 57:
            seen = True
            d = np.int64(c) - 48
            if w == 0 and d == 0:
                e -= 1
            elif nd < 18:
                w = w * 10 + d
                nd += 1
                e -= 1
            elif d != 0:
                inexact = True
            i += 1
            c = buf[i]
    if not seen:
        i, word = _word(buf, i)
        return 0.0, i, 1 if word else 2
    if c == 101 or c == 69:
        i += 1
        c = buf[i]
        eneg = False
        if c == 45:
            eneg = True
            i += 1
        elif c == 43:
            i += 1
        c = buf[i]
        if c < 48 or c > 57:
            return 0.0, i, 2
        ex = 0
        while c >= 48 and c <= 57:
            if ex < 100000:
                ex = ex * 10 + (np.int64(c) - 48)
            i += 1
            c = buf[i]
        e += -ex if eneg else ex
    if w == 0:
        return (-0.0 if neg else 0.0), i, 0
    if inexact or w > _TWO53 or e > 22 or e < -22:
        return 0.0, i, 1
    v = float(w) * _P10[e] if e >= 0 else float(w) / _P10[-e]
    return (-v if neg else v), i, 0


@jit_inline
def _vector(buf, i, line, out, row, width, allowed, slow, slow_dst, nsb, nslow, kind, store):
    """The numbers of a v/vt/vn line into ``out[row]``: (status 0 ok / 1 slow buffer full / 2 bad
    line, end, line, nsb, nslow). Numbers left to np.fromstring go to ``slow`` with their place."""
    cnt = 0
    while True:
        i, line = _ws(buf, i, line)
        c = buf[i]
        if c == 10 or c == 35:
            break
        ts = i
        val, i, how = _number(buf, i)
        if how == 2:
            return 2, i, line, nsb, nslow
        if store and cnt < width:
            if how == 0:
                out[row, cnt] = val
            else:
                n = i - ts
                if nsb + n + 1 > slow.shape[0] or nslow >= slow_dst.shape[0]:
                    return 1, i, line, nsb, nslow
                slow[nsb:nsb + n] = buf[ts:i]
                slow[nsb + n] = 32
                nsb += n + 1
                slow_dst[nslow, 0] = kind
                slow_dst[nslow, 1] = row * width + cnt
                nslow += 1
                out[row, cnt] = 0.0
        cnt += 1
    if cnt > 62 or not (allowed >> cnt) & 1:
        return 2, i, line, nsb, nslow
    if store:
        for k in range(cnt, width):
            out[row, k] = 0.0
    if c == 35:
        i, line = _eol(buf, i, line)
    return 0, i, line, nsb, nslow


@jit_inline
def _resolve(idx, present, n):
    """0-based index of a reference (-1 absent; _BAD for 0 or counting back past the first)."""
    if not present:
        return -1
    if idx > 0:
        return idx - 1
    if idx < 0 and n + idx >= 0:
        return n + idx
    return _BAD


@jit
def _scan(buf, end, st, verts, uvs, nrms, fv, ft, fn, events, slow, slow_dst, head, store):
    """Parse the lines of ``buf[st[_S_POS]:end]`` (``buf[end - 1]`` is a newline ending a logical
    line). Counters live in ``st`` and advance line by line, so every return is at a line start."""
    i = st[_S_POS]
    line = st[_S_LINE]
    nv, nvt, nvn, ntri = st[_S_NV], st[_S_NVT], st[_S_NVN], st[_S_NTRI]
    nev, nsb, nslow = st[_S_NEV], st[_S_NSB], st[_S_NSLOW]
    stop = st[_S_STOP]
    status = _DONE
    code = 0
    ls = i
    lline = line
    while i < end:
        ls = i
        lline = line
        i, line = _ws(buf, i, line)
        c = buf[i]
        if c == 10:
            i += 1
            line += 1
            continue
        if c == 35:
            i, line = _eol(buf, i, line)
            i += 1
            line += 1
            continue
        hs = i
        while not (_space(buf[i]) or buf[i] == 10 or buf[i] == 35 or buf[i] == 92):
            i += 1
        hl = i - hs
        c0 = buf[hs]
        c1 = buf[hs + 1] if hl > 1 else 0
        if hl == 1 and c0 == 102:  # f
            t = ntri
            k = 0
            av = at = an = pv = pt = pn = np.int64(0)
            bad = False
            full = False
            while True:
                i, line = _ws(buf, i, line)
                c = buf[i]
                if c == 10 or c == 35:
                    break
                fld = 0
                v0 = v1 = v2 = np.int64(0)
                p0 = p1 = p2 = False
                while True:
                    c = buf[i]
                    neg = False
                    if c == 45:
                        neg = True
                        i += 1
                        c = buf[i]
                        if c < 48 or c > 57:
                            bad = True
                            break
                    val = np.int64(0)
                    nd = 0
                    while c >= 48 and c <= 57:
                        val = val * 10 + (np.int64(c) - 48)
                        nd += 1
                        i += 1
                        c = buf[i]
                    if nd > 15:
                        bad = True
                        break
                    if nd > 0:
                        if neg:
                            val = -val
                        if fld == 0:
                            v0, p0 = val, True
                        elif fld == 1:
                            v1, p1 = val, True
                        else:
                            v2, p2 = val, True
                    if c == 47:
                        fld += 1
                        if fld > 2:
                            bad = True
                            break
                        i += 1
                    elif _ends_token(buf, i):
                        break
                    else:
                        bad = True
                        break
                if bad:
                    break
                rv = _resolve(v0, p0, nv)
                rt = _resolve(v1, p1, nvt)
                rn = _resolve(v2, p2, nvn)
                if k == 0:
                    av, at, an = rv, rt, rn
                elif k >= 2:
                    if store:
                        if t >= fv.shape[0]:
                            full = True
                            break
                        fv[t, 0], fv[t, 1], fv[t, 2] = av, pv, rv
                        ft[t, 0], ft[t, 1], ft[t, 2] = at, pt, rt
                        fn[t, 0], fn[t, 1], fn[t, 2] = an, pn, rn
                    t += 1
                pv, pt, pn = rv, rt, rn
                k += 1
            if full:
                status, code = _FULL, _FULL_TRI
                break
            if bad:
                status, code = _ERROR, _ERR_REF
                break
            if c == 35:
                i, line = _eol(buf, i, line)
            if k < 3:
                status, code = _ERROR, _ERR_FEW
                break
            if stop >= ntri and stop < t:
                status = _STOP
                break
            ntri = t
        elif hl == 1 and c0 == 118 or hl == 2 and c0 == 118 and (c1 == 116 or c1 == 110):  # v, vt, vn
            if hl == 1:
                if store and nv >= verts.shape[0]:
                    status, code = _FULL, _FULL_V
                    break
                r, i, line, nsb2, nslow2 = _vector(buf, i, line, verts, nv, 3, _ALLOW_V, slow, slow_dst,
                                                   nsb, nslow, 0, store)
                err = _ERR_V
            elif c1 == 116:
                if store and nvt >= uvs.shape[0]:
                    status, code = _FULL, _FULL_VT
                    break
                r, i, line, nsb2, nslow2 = _vector(buf, i, line, uvs, nvt, 2, _ALLOW_VT, slow, slow_dst,
                                                   nsb, nslow, 1, store)
                err = _ERR_VT
            else:
                if store and nvn >= nrms.shape[0]:
                    status, code = _FULL, _FULL_VN
                    break
                r, i, line, nsb2, nslow2 = _vector(buf, i, line, nrms, nvn, 3, _ALLOW_VN, slow, slow_dst,
                                                   nsb, nslow, 2, store)
                err = _ERR_VN
            if r == 1:
                status, code = _FULL, _FULL_SLOW
                break
            if r == 2:
                status, code = _ERROR, err
                break
            nsb, nslow = nsb2, nslow2
            if hl == 1:
                nv += 1
            elif c1 == 116:
                nvt += 1
            else:
                nvn += 1
        else:
            kind = 0
            if hl == 6 and c0 == 117 and c1 == 115 and buf[hs + 2] == 101 and buf[hs + 3] == 109 \
                    and buf[hs + 4] == 116 and buf[hs + 5] == 108:
                kind = _E_USEMTL
            elif hl == 6 and c0 == 109 and c1 == 116 and buf[hs + 2] == 108 and buf[hs + 3] == 108 \
                    and buf[hs + 4] == 105 and buf[hs + 5] == 98:
                kind = _E_MTLLIB
            elif hl == 1 and (c0 == 111 or c0 == 103):  # o, g
                kind = _E_GROUP
            elif hl == 1 and c0 == 115:  # s: smoothing groups (shading is flat)
                kind = -1
            if kind == 0:  # another kind of line: counted, its name kept once
                st[_S_NOTHER] += 1
                if st[_S_FIRSTOTHER] < 0:
                    st[_S_FIRSTOTHER] = lline
                n = min(hl, _HEAD_KEEP)
                same = n == st[_S_HEADLEN]
                if same:
                    for k in range(n):
                        if head[k] != buf[hs + k]:
                            same = False
                            break
                if not same:
                    if nev >= events.shape[0]:
                        st[_S_NOTHER] -= 1
                        status, code = _FULL, _FULL_EVENTS
                        break
                    head[:n] = buf[hs:hs + n]
                    st[_S_HEADLEN] = n
                    events[nev, 0], events[nev, 1], events[nev, 2] = _E_OTHER, lline, hs
                    events[nev, 3], events[nev, 4] = hs + n, ntri
                    nev += 1
                i, line = _eol(buf, i, line)
            elif kind == -1:
                i, line = _eol(buf, i, line)
            else:
                if nev >= events.shape[0]:
                    status, code = _FULL, _FULL_EVENTS
                    break
                i, line = _ws(buf, i, line)
                rs = i
                i, line = _eol(buf, i, line)
                events[nev, 0], events[nev, 1], events[nev, 2] = kind, lline, rs
                events[nev, 3], events[nev, 4] = i, ntri
                nev += 1
        i += 1   # past the newline
        line += 1
    if status != _DONE:
        st[_S_POS], st[_S_LINE] = ls, lline
        st[_S_ELINE], st[_S_ESTART] = lline, ls
    else:
        st[_S_POS], st[_S_LINE] = i, line
    st[_S_NV], st[_S_NVT], st[_S_NVN], st[_S_NTRI] = nv, nvt, nvn, ntri
    st[_S_NEV], st[_S_NSB], st[_S_NSLOW], st[_S_CODE] = nev, nsb, nslow, code
    return status


@jit
def _cut(buf, n):
    """Bytes of ``buf[:n]`` up to and with its last newline that ends a logical line (0: none)."""
    i = n - 1
    while i >= 0:
        if buf[i] == 10:
            j = i - 1
            if j >= 0 and buf[j] == 13:
                j -= 1
            if not (j >= 0 and buf[j] == 92):
                return i + 1
        i -= 1
    return 0


# --- the driver: chunks in, arrays out ----------------------------------------------------------

_NEEDS = {"v": "3 numbers (4 with w, 6 with a colour)", "vt": "1 to 3 numbers", "vn": "3 numbers"}
_ERR_KIND = {_ERR_V: "v", _ERR_VT: "vt", _ERR_VN: "vn"}


class _Arrays:
    """The growing outputs: capacity projected from the bytes read so far (pages never written
    cost no memory), trimmed in place at the end."""

    def __init__(self, size: int):
        # Room for a file of short lines: a vertex per 24 bytes, a triangle per 16 ("f 1 2 3" is 8).
        # Only the rows written take memory; a denser file grows the arrays (one copy each time).
        rows = max(1024, size // 24)
        self.verts = np.empty((rows, 3))
        self.uvs = np.empty((rows, 2))
        self.nrms = np.empty((rows, 3))
        self.fv, self.ft, self.fn = (np.empty((max(1024, size // 16), 3), dtype=np.int64) for _ in range(3))

    def grow(self, which: int, st: np.ndarray, consumed: int, size: int) -> None:
        names, count = {_FULL_V: (("verts",), st[_S_NV]), _FULL_VT: (("uvs",), st[_S_NVT]),
                        _FULL_VN: (("nrms",), st[_S_NVN]), _FULL_TRI: (("fv", "ft", "fn"), st[_S_NTRI])}[which]
        for name in names:
            old = getattr(self, name)
            # what the rest of the file holds at the density read so far, and at least 1.5x
            projected = int(count / max(consumed, 1) * max(size, consumed) * 1.05) + 1024
            new = np.empty((max(projected, int(len(old) * 1.5) + 1024),) + old.shape[1:], dtype=old.dtype)
            new[:count] = old[:count]
            setattr(self, name, new)
            del old

    def trim(self, st: np.ndarray) -> None:
        for name, n in (("verts", st[_S_NV]), ("uvs", st[_S_NVT]), ("nrms", st[_S_NVN]), ("fv", st[_S_NTRI]),
                        ("ft", st[_S_NTRI]), ("fn", st[_S_NTRI])):
            a = getattr(self, name)
            a.resize((int(n), a.shape[1]), refcheck=False)  # realloc: in place, no second copy


def _line_text(buf: np.ndarray, start: int, end: int) -> tuple[bytes, str]:
    """The logical line at ``start`` (continuations joined), and its first 60 characters shown."""
    raw = buf[start:min(end, start + 4096)].tobytes()
    raw = raw.replace(b"\\\r\n", b" ").replace(b"\\\n", b" ").split(b"\n", 1)[0]
    raw = raw.replace(b"\t", b" ").replace(b"\r", b"").strip()
    return raw, raw[:60].decode("utf-8", "replace")


def _numbers_from_text(text: bytes, count: int) -> np.ndarray:
    """``count`` numbers the kernel left to numpy's correctly rounded reader."""
    with pywarnings.catch_warnings():
        pywarnings.simplefilter("ignore")
        try:
            vals = np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            vals = np.zeros(0)
    if len(vals) != count:  # the kernel checked each word's form; read them one by one, as Python does
        vals = np.array([float(w) for w in text.split()])
    return vals


def _parse(f, size: int, reopen, folder: Path | None, max_bytes: int | None, stop: int = -1):
    """Read ``f`` chunk by chunk through ``_scan``. With ``stop`` >= 0 nothing is stored: the line
    that made triangle ``stop`` is found, returned as (line number, its bytes, v/vt/vn read before)."""
    store = stop < 0
    st = np.zeros(_NSTATE, dtype=np.int64)
    st[_S_FIRSTOTHER] = -1
    st[_S_STOP] = stop
    out = _Arrays(size if store else 0)
    events = np.zeros((_EVENTS, 5), dtype=np.int64)
    slow = np.zeros(_SLOW_BYTES, dtype=np.uint8)
    slow_dst = np.zeros((len(slow) // 2, 2), dtype=np.int64)
    head = np.zeros(_HEAD_KEEP, dtype=np.uint8)
    buf = np.empty(_CHUNK + 8, dtype=np.uint8)
    n = 0          # bytes in buf
    consumed = 0   # bytes of the file before buf[0]
    eof = False
    first = True
    usemtl: list[tuple[int, str]] = []
    mtllibs: list[str] = []
    groups: list[str] = []
    others: set[str] = set()
    while not eof:
        mv = memoryview(buf)
        while n < len(buf) - 8:
            got = f.readinto(mv[n:len(buf) - 8])
            if not got:
                eof = True
                break
            n += got
        del mv
        if max_bytes is not None and consumed + n > max_bytes:
            raise ValueError(f"above the {max_bytes} byte limit for meshes")
        if first:
            first = False
            if (buf[:min(n, 4096)] == 0).any():
                raise ValueError("not an OBJ text file (binary data)")
        if eof:
            buf[n:n + 2] = 10  # a final newline (two: one may end a continuation)
            end = n + 2
        else:
            end = _cut(buf, n)
            if end == 0:  # one line longer than the buffer
                bigger = np.empty(2 * len(buf), dtype=np.uint8)
                bigger[:n] = buf[:n]
                buf = bigger
                continue
        st[_S_POS] = 0
        while True:
            status = _scan(buf, end, st, out.verts, out.uvs, out.nrms, out.fv, out.ft, out.fn,
                           events, slow, slow_dst, head, store)
            pending = int(st[_S_NSB])
            if st[_S_NSLOW]:
                vals = _numbers_from_text(slow[:st[_S_NSB]].tobytes(), int(st[_S_NSLOW]))
                dst = slow_dst[:st[_S_NSLOW]]
                for kind, arr in enumerate((out.verts, out.uvs, out.nrms)):
                    sel = dst[:, 0] == kind
                    if sel.any():
                        arr.reshape(-1)[dst[sel, 1]] = vals[sel]
            st[_S_NSB] = st[_S_NSLOW] = 0
            for kind, _, s, e, t in events[:st[_S_NEV]].tolist():
                if kind == _E_OTHER:
                    others.add(buf[s:e].tobytes().decode("utf-8", "replace"))
                else:
                    name = _name(buf[s:e].tobytes())
                    (usemtl.append((t, name)) if kind == _E_USEMTL else
                     mtllibs.append(name) if kind == _E_MTLLIB else groups.append(name))
            st[_S_NEV] = 0
            if status == _DONE:
                break
            if status == _FULL:
                code = int(st[_S_CODE])
                if code in (_FULL_V, _FULL_VT, _FULL_VN, _FULL_TRI):
                    out.grow(code, st, consumed + int(st[_S_POS]), size)
                elif code == _FULL_SLOW and pending == 0:  # flushed above; one line needs more room
                    slow = np.zeros(2 * len(slow), dtype=np.uint8)
                    slow_dst = np.zeros((len(slow) // 2, 2), dtype=np.int64)
                continue
            line_no, start = int(st[_S_ELINE]) + 1, int(st[_S_ESTART])
            raw, shown = _line_text(buf, start, end)
            if status == _STOP:
                return line_no, raw, (int(st[_S_NV]), int(st[_S_NVT]), int(st[_S_NVN]))
            code = int(st[_S_CODE])
            if code == _ERR_REF:
                raise ValueError(f"line {line_no}: a face reference must be a, a/b, a//c or a/b/c "
                                 f"(integers), got {shown!r}")
            if code == _ERR_FEW:
                raise ValueError(f"line {line_no}: a face needs at least 3 vertices")
            kind = _ERR_KIND[code]
            raise ValueError(f"line {line_no}: '{kind}' needs {_NEEDS[kind]}, got {shown!r}")
        rest = n - end if not eof else 0
        if rest:
            buf[:rest] = buf[end:n].copy()
        consumed += end
        n = rest
    if not store:
        raise AssertionError("triangle not found")  # the caller found it in a complete read

    if st[_S_NTRI] == 0:
        raise ValueError("no faces ('f' lines)")
    out.trim(st)
    nv, nvt, nvn = int(st[_S_NV]), int(st[_S_NVT]), int(st[_S_NVN])
    for col, (idx, total, name) in enumerate(((out.fv, nv, "vertex"), (out.ft, nvt, "texture coordinate"),
                                              (out.fn, nvn, "normal"))):
        if idx.max() >= total or (col == 0 and idx.min() < 0):
            flat = idx.reshape(-1)
            j = int(np.argmax((flat >= total) | (flat < 0))) if col == 0 else int(np.argmax(flat >= total))
            del out  # the arrays are not needed to find the line
            raise ValueError(_range_error(reopen, j // 3, col, total, name))
    if not np.isfinite(out.verts).all():
        raise ValueError("NaN or infinite vertex coordinates")
    warnings = []
    if st[_S_NOTHER]:
        names = sorted(others)
        warnings.append(f"ignored {int(st[_S_NOTHER])} OBJ lines of kind {', '.join(names[:8])} "
                        f"(first at line {int(st[_S_FIRSTOTHER]) + 1})")
    material_names, face_material = _face_materials(usemtl, int(st[_S_NTRI]))
    libs = [n for rest in mtllibs for n in mtllib_names(rest, folder)]
    return ObjMesh(out.verts, out.fv, out.uvs, out.nrms, out.ft, out.fn, face_material, material_names,
                   libs, list(dict.fromkeys(groups)), warnings)


def _range_error(reopen, tri: int, col: int, total: int, name: str) -> str:
    """The message for the first reference out of range: its line found by reading again."""
    with reopen() as f:
        line_no, raw, before = _parse(f, 0, reopen, None, None, stop=tri)
    avail = before[col]
    for ref in raw.split(b"#", 1)[0].split()[1:]:
        parts = ref.split(b"/")
        text = parts[col] if col < len(parts) else b""
        if not text:
            if col == 0:
                return f"line {line_no}: {name} index missing"
            continue
        idx = int(text)
        out = idx + avail if idx < 0 else idx - 1
        if idx == 0 or out < 0 or out >= total:
            return (f"line {line_no}: {name} index {idx} is out of range ({avail} read before this line, "
                    f"{total} in the file)")
    return f"line {line_no}: {name} index out of range"


def _face_materials(usemtl: list[tuple[int, str]], ntri: int) -> tuple[list[str], np.ndarray]:
    """The ``usemtl`` in force at each triangle (-1 before any): names in first-use order."""
    if not usemtl:
        return [], np.full(ntri, -1, dtype=np.int32)
    uniq = list(dict.fromkeys(name for _, name in usemtl))
    code = {n: k for k, n in enumerate(uniq)}
    starts = np.array([t for t, _ in usemtl] + [ntri], dtype=np.int64)
    codes = np.array([-1] + [code[n] for _, n in usemtl], dtype=np.int32)
    lengths = np.diff(np.concatenate([[0], starts]))
    return uniq, np.repeat(codes, lengths)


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
