"""Textures drawn at the hit, not averaged: Mitsuba's ``bitmap`` and ``checkerboard``.

A scene's textures live in one ``TextureTable``: every bitmap's texels in one flat float32 array
of linear RGB (8-bit PNG/JPEG sRGB-decoded as Mitsuba 3 does unless ``raw``; EXR read as linear),
with per texture its width, height, offset into that array, wrap mode, filter, uv transform (the
2x3 affine part of Mitsuba's ``to_uv``) and, for a checkerboard, its two colours. ``texture_rgb``
is the scalar numba kernel that evaluates texture t at (u, v); ``TextureTable.eval`` runs it over
arrays. Every op, in every process, evaluates the same kernel on the same uv (the request's
``uv`` field, float32 on the wire), so embedded and cluster images agree bit for bit.

Definitions (Mitsuba 3, checked against its scalar_rgb ``eval`` in tests/test_textures.py):
uv' = to_uv (u, v, 1); bilinear: x = u' w - 1/2, y = v' h - 1/2, the four texels around (x, y)
wrapped one by one (repeat: modulo; mirror: reflected at each edge; clamp: to the edge) and
blended; nearest: texel floor(u' w), floor(v' h). Row 0 is the image's top row at v' = 0.
Checkerboard: color0 where frac(u') > 1/2 equals frac(v') > 1/2, else color1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..documents import shown
from ..sampling.jit import jit, jit_inline
from .checks import Problems, check_keys, join, read_choice, read_matrix, read_rgb

BITMAP, CHECKERBOARD = 0, 1
WRAP_MODES = {"repeat": 0, "mirror": 1, "clamp": 2}
FILTERS = {"bilinear": 0, "nearest": 1}
TEXTURE_TYPES = {"bitmap", "checkerboard"}
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".exr"}
# Decoding a larger image takes GBs (PIL itself refuses 179 M pixels); as the XML reader's limit.
MAX_PIXELS = 100_000_000
# uv' magnitudes beyond this are clamped before flooring to texel indices: keeps hostile or huge
# uv (float32 from the wire) from overflowing int64; far past any texture's repeat count.
_UV_LIMIT = 1e7


@dataclass
class TextureDesc:
    """One texture as a scene names it (docs/scene-format.md, "Textures")."""

    type: str                                   # bitmap | checkerboard
    filename: Path | None = None                # bitmap: resolved path inside the scene's folder
    raw: bool = False                           # bitmap: values are linear already (no sRGB decoding)
    filter: str = "bilinear"
    wrap: str = "repeat"
    to_uv: np.ndarray = field(default_factory=lambda: np.eye(4))
    color0: np.ndarray = field(default_factory=lambda: np.full(3, 0.4))   # checkerboard (Mitsuba's defaults)
    color1: np.ndarray = field(default_factory=lambda: np.full(3, 0.2))

    def key(self) -> tuple:
        """What makes two descriptions the same texture (shared by the materials naming it)."""
        return (self.type, str(self.filename), self.raw, self.filter, self.wrap, self.to_uv.tobytes(),
                self.color0.tobytes(), self.color1.tobytes())


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """The sRGB transfer function inverted (IEC 61966-2-1), as Mitsuba decodes 8-bit images."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def load_image(path: Path, raw: bool = False) -> np.ndarray:
    """(h, w, 3) float32 linear RGB of a PNG, JPEG or EXR file; raises ValueError saying why not.
    8- and 16-bit PNG/JPEG are sRGB-decoded unless ``raw``; EXR is linear. Grey images are
    replicated to RGB, alpha dropped."""
    suffix = path.suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise ValueError(f"{path.name}: only PNG, JPEG and EXR textures are read")
    if suffix == ".exr":
        return _load_exr(path)
    from PIL import Image

    try:
        with Image.open(path) as im:
            if im.width * im.height > MAX_PIXELS:
                raise ValueError(f"{path.name}: {im.width} x {im.height} pixels, above {MAX_PIXELS:,}")
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(im, dtype=np.float64) / 65535.0
                a = np.repeat(a[..., None], 3, axis=2)
            else:
                a = np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0
    except ValueError:
        raise
    except Exception as exc:  # PIL raises many kinds for broken images
        raise ValueError(f"{path.name}: cannot read image ({exc})") from None
    if not raw:
        a = srgb_to_linear(a)
    return np.ascontiguousarray(a, dtype=np.float32)


def _load_exr(path: Path) -> np.ndarray:
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            ch = f.channels()
            if "RGB" in ch:
                a = np.asarray(ch["RGB"].pixels, dtype=np.float32)
            elif "RGBA" in ch:
                a = np.asarray(ch["RGBA"].pixels, dtype=np.float32)[..., :3]
            elif all(c in ch for c in "RGB"):
                a = np.stack([np.asarray(ch[c].pixels, dtype=np.float32) for c in "RGB"], axis=-1)
            elif "Y" in ch:
                a = np.repeat(np.asarray(ch["Y"].pixels, dtype=np.float32)[..., None], 3, axis=2)
            else:
                raise ValueError(f"{path.name}: no R, G, B (or Y) channels (has {', '.join(sorted(ch))[:80]})")
    except ValueError:
        raise
    except Exception as exc:
        raise ValueError(f"{path.name}: cannot read EXR ({exc})") from None
    if a.ndim != 3 or a.shape[0] * a.shape[1] > MAX_PIXELS:
        raise ValueError(f"{path.name}: unexpected image shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{path.name}: NaN or infinite texels")
    return np.ascontiguousarray(a, dtype=np.float32)


def uv_matrix(to_uv: np.ndarray) -> np.ndarray:
    """The 2x3 affine map of uv a 4x4 ``to_uv`` stands for (its x, y rows; z ignored)."""
    m = np.asarray(to_uv, dtype=np.float64)
    return np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]]])


class TextureTable:
    """Every texture of a scene as arrays (row t: texture t); ``texels`` holds all bitmaps."""

    def __init__(self, descs: list[TextureDesc]):
        n = len(descs)
        self.descs = list(descs)
        self.kind = np.zeros(n, np.int8)
        self.width = np.ones(n, np.int64)
        self.height = np.ones(n, np.int64)
        self.offset = np.zeros(n, np.int64)
        self.wrap = np.zeros(n, np.int8)
        self.filter = np.zeros(n, np.int8)
        self.to_uv = np.zeros((n, 2, 3))
        self.color0 = np.zeros((n, 3))
        self.color1 = np.zeros((n, 3))
        self.mean = np.zeros((n, 3))   # what an op that does not draw textures uses (docs/materials.md)
        parts, at = [], 0
        for t, d in enumerate(descs):
            self.wrap[t], self.filter[t] = WRAP_MODES[d.wrap], FILTERS[d.filter]
            self.to_uv[t] = uv_matrix(d.to_uv)
            if d.type == "checkerboard":
                self.kind[t] = CHECKERBOARD
                self.color0[t], self.color1[t] = d.color0, d.color1
                self.mean[t] = 0.5 * (d.color0 + d.color1)
                continue
            img = load_image(d.filename, d.raw)
            h, w = img.shape[:2]
            self.kind[t], self.width[t], self.height[t], self.offset[t] = BITMAP, w, h, at
            parts.append(img.reshape(-1, 3))
            self.mean[t] = img.reshape(-1, 3).mean(axis=0, dtype=np.float64)
            at += w * h
        self.texels = np.ascontiguousarray(np.concatenate(parts) if parts else np.zeros((1, 3), np.float32))

    def __len__(self) -> int:
        return len(self.kind)

    @property
    def args(self) -> tuple:
        """The arrays ``texture_rgb`` takes, in its order."""
        return (self.kind, self.width, self.height, self.offset, self.wrap, self.filter, self.to_uv,
                self.color0, self.color1, self.texels)

    def eval(self, index: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """(n, 3) linear RGB of texture ``index[i]`` at ``uv[i]`` (index -1: 0, the caller's constant)."""
        index = np.ascontiguousarray(index, dtype=np.int64)
        uv = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        out = np.zeros((len(index), 3))
        _eval_many(index, uv, *self.args, out)
        return out


@jit_inline
def _wrap(i, n, mode):
    """Texel index i on an axis of n texels under wrap mode (0 repeat, 1 mirror, 2 clamp)."""
    if mode == 0:
        return i % n
    if mode == 1:
        j = i % (2 * n)
        return 2 * n - 1 - j if j >= n else j
    return min(max(i, 0), n - 1)


@jit_inline
def texture_rgb(t, u, v, kind, width, height, offset, wrap, filt, to_uv, color0, color1, texels):
    """Linear RGB of texture t at (u, v) (the module's docstring has the definitions)."""
    uu = to_uv[t, 0, 0] * u + to_uv[t, 0, 1] * v + to_uv[t, 0, 2]
    vv = to_uv[t, 1, 0] * u + to_uv[t, 1, 1] * v + to_uv[t, 1, 2]
    if not (math.isfinite(uu) and math.isfinite(vv)):
        uu, vv = 0.0, 0.0
    uu = min(max(uu, -_UV_LIMIT), _UV_LIMIT)
    vv = min(max(vv, -_UV_LIMIT), _UV_LIMIT)
    if kind[t] == CHECKERBOARD:
        mx = uu - math.floor(uu) > 0.5
        my = vv - math.floor(vv) > 0.5
        if mx == my:
            return color0[t, 0], color0[t, 1], color0[t, 2]
        return color1[t, 0], color1[t, 1], color1[t, 2]
    w, h, off, mode = width[t], height[t], offset[t], wrap[t]
    if filt[t] == 1:
        x = _wrap(np.int64(math.floor(uu * w)), w, mode)
        y = _wrap(np.int64(math.floor(vv * h)), h, mode)
        k = off + y * w + x
        return np.float64(texels[k, 0]), np.float64(texels[k, 1]), np.float64(texels[k, 2])
    x = uu * w - 0.5
    y = vv * h - 0.5
    fx, fy = math.floor(x), math.floor(y)
    ax, ay = x - fx, y - fy
    x0 = _wrap(np.int64(fx), w, mode)
    x1 = _wrap(np.int64(fx) + 1, w, mode)
    y0 = _wrap(np.int64(fy), h, mode)
    y1 = _wrap(np.int64(fy) + 1, h, mode)
    k00, k10 = off + y0 * w + x0, off + y0 * w + x1
    k01, k11 = off + y1 * w + x0, off + y1 * w + x1
    w00, w10, w01, w11 = (1.0 - ax) * (1.0 - ay), ax * (1.0 - ay), (1.0 - ax) * ay, ax * ay
    r = w00 * texels[k00, 0] + w10 * texels[k10, 0] + w01 * texels[k01, 0] + w11 * texels[k11, 0]
    g = w00 * texels[k00, 1] + w10 * texels[k10, 1] + w01 * texels[k01, 1] + w11 * texels[k11, 1]
    b = w00 * texels[k00, 2] + w10 * texels[k10, 2] + w01 * texels[k01, 2] + w11 * texels[k11, 2]
    return r, g, b


@jit
def _eval_many(index, uv, kind, width, height, offset, wrap, filt, to_uv, color0, color1, texels, out):
    for i in range(index.shape[0]):
        t = index[i]
        if t < 0:
            continue
        out[i, 0], out[i, 1], out[i, 2] = texture_rgb(t, uv[i, 0], uv[i, 1], kind, width, height, offset, wrap,
                                                      filt, to_uv, color0, color1, texels)


def read_texture(d: dict, path: str, base_dir: Path, probs: Problems) -> TextureDesc | None:
    """A texture of the scene YAML (``{type: bitmap, filename, ...}`` or ``{type: checkerboard,
    ...}``), every problem recorded with its path; the file must lie inside the scene's folder."""
    t = read_choice(d.get("type"), TEXTURE_TYPES, join(path, "type"), probs)
    if t is None:
        return None
    common = {"type", "to_uv"}
    if t == "bitmap":
        check_keys(d, common | {"filename", "raw", "filter_type", "wrap_mode"}, path, probs, required={"filename"})
    else:
        check_keys(d, common | {"color0", "color1"}, path, probs)
    tex = TextureDesc(t)
    if "to_uv" in d:
        m = read_matrix(d["to_uv"], join(path, "to_uv"), probs)
        tex.to_uv = m if m is not None else tex.to_uv
    if t == "checkerboard":
        for key in ("color0", "color1"):
            if key in d:
                c = read_rgb(d[key], join(path, key), probs)
                if c is not None and c.max() > 1:
                    probs.add(join(path, key), f"albedo above 1 creates energy, got {shown(c.tolist())}")
                if c is not None:
                    setattr(tex, key, c)
        return tex
    tex.wrap = read_choice(d.get("wrap_mode", "repeat"), set(WRAP_MODES), join(path, "wrap_mode"), probs) or "repeat"
    tex.filter = read_choice(d.get("filter_type", "bilinear"), set(FILTERS), join(path, "filter_type"),
                             probs) or "bilinear"
    raw = d.get("raw", False)
    if not isinstance(raw, bool):
        probs.add(join(path, "raw"), f"expected true or false, got {shown(raw)}")
    tex.raw = bool(raw) if isinstance(raw, bool) else False
    tex.filename = texture_path(d.get("filename"), base_dir, join(path, "filename"), probs)
    return tex if tex.filename is not None else None


def texture_path(f: Any, base_dir: Path, path: str, probs: Problems) -> Path | None:
    """The resolved image file ``f`` names, when it is one inside the scene's folder that reads."""
    if not isinstance(f, str) or not f or "\0" in f:
        probs.add(path, f"expected a file path, got {shown(f)}")
        return None
    p = (base_dir / f).resolve()
    if not p.is_relative_to(base_dir.resolve()):
        probs.add(path, f"{shown(f)} escapes the scene's folder")
        return None
    if p.suffix.lower() not in IMAGE_SUFFIXES:
        probs.add(path, f"{shown(f)}: only PNG, JPEG and EXR textures are supported")
        return None
    if not p.is_file():
        probs.add(path, f"{shown(f)}: no such file")
        return None
    try:
        load_image(p, True)   # read now: a broken texture is an error naming it, not a grey surface
    except ValueError as exc:
        probs.add(path, str(exc)[:200])
        return None
    return p
