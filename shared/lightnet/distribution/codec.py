"""Bundles on the wire: a msgpack map with a versioned header and numpy arrays as raw buffers.

Arrays travel as little-endian bytes with their dtype and shape, so float64 results arrive bit
for bit. Decoding never trusts its input: a size limit is checked before unpacking, msgpack's own
length limits bound every container, dtypes and ranks come from a whitelist, and every problem is
a ``CodecError`` naming the field. Nothing is ever unpickled.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from ..errors import CodecError, IntegrityError
from .integrity import sign, verify

VERSION = 1
KINDS = ("request", "result", "error", "data")
DTYPES = {"<f8", "<f4", "<i4", "<i8", "<u2", "<u4", "<u8", "|u1", "|b1"}
MAX_RANK = 3
DEFAULT_MAX_BYTES = 64 << 20


@dataclass
class Header:
    """Who a bundle is for and where its answer goes."""

    kind: str
    network: str
    node: str
    bundle_id: str
    reply_to: str = ""
    attempt: int = 0
    created_at: float = field(default_factory=time.time)
    trace_id: str = ""

    _FIELDS = {"kind": str, "network": str, "node": str, "bundle_id": str, "reply_to": str,
               "attempt": int, "created_at": float, "trace_id": str}


@dataclass
class Message:
    """A decoded message: its header, its named arrays and its small plain metadata."""

    header: Header
    arrays: dict[str, np.ndarray]
    meta: dict[str, Any]


def encode(header: Header, arrays: dict[str, np.ndarray] | None = None, meta: dict | None = None) -> bytes:
    """Pack a header, named arrays and small plain metadata into one message."""
    # The same msgpack document as packb({"v", "h", "a": {name: {dtype, shape, data}}, "m"}) would
    # give, framed by hand: each array's buffer is copied once, straight into the message (packb
    # copied every buffer twice and regrew its output: 0.8 ms for an 8192-request bundle).
    arrays = arrays or {}
    if len(arrays) > 0xFFFF:
        raise CodecError(f"a: {len(arrays)} arrays, at most 65535")
    parts = [b"\x84", _PACK("v"), _PACK(VERSION), _PACK("h"), _PACK({k: getattr(header, k) for k in Header._FIELDS}),
             _PACK("a"), bytes([0x80 | len(arrays)]) if len(arrays) < 16 else b"\xde" + len(arrays).to_bytes(2, "big")]
    for name, a in arrays.items():
        a = np.asarray(a)
        le = a.dtype.newbyteorder("<") if a.dtype.byteorder not in ("|", "<", "=") else a.dtype
        a = np.ascontiguousarray(a, dtype=le)
        parts += [_PACK(name), _ARRAY_MAP, _PACK(a.dtype.str), _SHAPE, _PACK(list(a.shape)), _DATA,
                  b"\xc6" + a.nbytes.to_bytes(4, "big"), memoryview(a).cast("B") if a.nbytes else b""]
    parts += [_PACK("m"), _PACK(meta or {})]
    return sign(b"".join(parts))  # tagged when a cluster key is set


def _PACK(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


_ARRAY_MAP = b"\x83" + _PACK("dtype")   # {"dtype": ..., "shape": ..., "data": bin32}
_SHAPE = _PACK("shape")
_DATA = _PACK("data")


def decode(raw: Any, max_bytes: int = DEFAULT_MAX_BYTES) -> Message:
    """Unpack and check a message; raises CodecError naming the field for anything malformed."""
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        raise CodecError(f"message: expected bytes, got {type(raw).__name__}")
    if len(raw) > max_bytes:
        raise CodecError(f"message: {len(raw)} bytes exceeds the limit of {max_bytes}")
    try:
        raw = verify(raw)
    except IntegrityError as exc:
        raise CodecError(str(exc)) from None
    try:
        doc = msgpack.unpackb(bytes(raw), raw=False, strict_map_key=True, use_list=True,
                              max_bin_len=max_bytes, max_str_len=1 << 20, max_array_len=1 << 16,
                              max_map_len=1 << 12, max_ext_len=0)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise CodecError(f"message: not a valid msgpack document ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict):
        raise CodecError("message: expected a map with v, h, a, m")
    if doc.get("v") != VERSION:
        raise CodecError(f"v: unsupported version {doc.get('v')!r} (this build speaks {VERSION})")
    header = _header(doc.get("h"))
    arrays = _arrays(doc.get("a", {}))
    meta = doc.get("m", {})
    if not isinstance(meta, dict):
        raise CodecError("m: expected a map")
    return Message(header, arrays, meta)


def _header(h: Any) -> Header:
    if not isinstance(h, dict):
        raise CodecError("h: expected a header map")
    vals = {}
    for k, t in Header._FIELDS.items():
        if k not in h:
            raise CodecError(f"h.{k}: missing")
        v = h[k]
        if t is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, t) or isinstance(v, bool):
            raise CodecError(f"h.{k}: expected {t.__name__}, got {type(v).__name__}")
        vals[k] = v
    if vals["kind"] not in KINDS:
        raise CodecError(f"h.kind: unknown kind {vals['kind']!r} (known: {', '.join(KINDS)})")
    return Header(**vals)


def _arrays(a: Any) -> dict[str, np.ndarray]:
    if not isinstance(a, dict):
        raise CodecError("a: expected a map of arrays")
    out = {}
    for name, d in a.items():
        path = f"a.{name}"
        if not isinstance(d, dict) or set(d) != {"dtype", "shape", "data"}:
            raise CodecError(f"{path}: expected a map with dtype, shape, data")
        dt, shape, data = d["dtype"], d["shape"], d["data"]
        if dt not in DTYPES:
            raise CodecError(f"{path}.dtype: {dt!r} not allowed (allowed: {', '.join(sorted(DTYPES))})")
        if not isinstance(shape, list) or not 1 <= len(shape) <= MAX_RANK:
            raise CodecError(f"{path}.shape: rank must be 1 to {MAX_RANK}")
        if not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 1 << 40 for s in shape):
            raise CodecError(f"{path}.shape: dimensions must be non-negative integers")
        if not isinstance(data, bytes):
            raise CodecError(f"{path}.data: expected bytes")
        dtype = np.dtype(dt)
        # Python integers: np.prod would wrap around for huge shapes and let a bogus one through.
        want = math.prod(shape) * dtype.itemsize
        if want != len(data):
            raise CodecError(f"{path}.data: {len(data)} bytes, shape {shape} of {dt} needs {want}")
        out[name] = np.frombuffer(data, dtype=dtype).reshape(shape)
    return out


# Lossless narrowing of a request's integer fields on the wire: a bundle's sample ids are one
# tile's (pixel, sample) counters, so they fit in 32 bits above the bundle's least id, and a scene
# has far fewer than 65536 materials. 36 -> 30 bytes per pathtrace request; the values arrive bit
# for bit, so nothing an op computes depends on it. A bundle where they do not fit goes as is.
SAMPLE_BASE, SAMPLE_DELTA, MATERIAL_U2 = "sample_id@base", "sample_id@u4", "material@u2"
_PACKED = {SAMPLE_BASE: "sample_id", SAMPLE_DELTA: "sample_id", MATERIAL_U2: "material"}


def wire_request_arrays(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A request bundle's fields as they travel: ``RequestBundle.wire_arrays`` (float32 points
    and directions), with the integer fields narrowed losslessly where they fit."""
    from ..lighting.bundle import RequestBundle
    out = RequestBundle.wire_arrays(arrays)
    ids = out.get("sample_id")
    if ids is not None and ids.ndim == 1 and len(ids):
        lo = ids.min()
        if int(ids.max()) - int(lo) < 1 << 32:
            del out["sample_id"]
            out[SAMPLE_BASE] = np.array([lo], dtype=np.uint64)
            out[SAMPLE_DELTA] = (ids - lo).astype(np.uint32)
    mat = out.get("material")
    if mat is not None and mat.ndim == 1 and len(mat) and mat.min() >= 0 and mat.max() < 1 << 16:
        del out["material"]
        out[MATERIAL_U2] = mat.astype(np.uint16)
    return out


def _unpack_narrowed(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``a`` with the narrowed fields of ``wire_request_arrays`` widened back (checked first)."""
    if not any(k in a for k in _PACKED):
        return a
    a = dict(a)
    for k, f in _PACKED.items():
        if k in a and f in a:
            raise CodecError(f"a.{k}: the bundle also carries {f}")
    if (SAMPLE_BASE in a) != (SAMPLE_DELTA in a):
        raise CodecError(f"a.{SAMPLE_BASE}, a.{SAMPLE_DELTA}: one without the other")
    if SAMPLE_DELTA in a:
        base, delta = a.pop(SAMPLE_BASE), a.pop(SAMPLE_DELTA)
        if base.dtype.str != "<u8" or base.shape != (1,):
            raise CodecError(f"a.{SAMPLE_BASE}: expected one <u8, got {base.dtype.str} of shape {tuple(base.shape)}")
        if delta.dtype.str != "<u4" or delta.ndim != 1:
            raise CodecError(f"a.{SAMPLE_DELTA}: expected a rank-1 <u4 array, got {delta.dtype.str} of rank {delta.ndim}")
        with np.errstate(over="ignore"):   # any uint64 is a valid id: a wrapped sum is one too
            a["sample_id"] = delta.astype(np.uint64) + base[0]
    if MATERIAL_U2 in a:
        m = a.pop(MATERIAL_U2)
        if m.dtype.str != "<u2" or m.ndim != 1:
            raise CodecError(f"a.{MATERIAL_U2}: expected a rank-1 <u2 array, got {m.dtype.str} of rank {m.ndim}")
        a["material"] = m.astype(np.int32)
    return a


def request_arrays(msg: Message, needs=None) -> dict[str, np.ndarray]:
    """The arrays of a request bundle, checked against the RequestBundle layout, in its compute
    dtypes. A bundle carries the fields its node reads (``needs``; default the whole layout, ``()``
    any that are there, at least one): each in its wire dtype (``RequestBundle.WIRE``) or its
    compute dtype; fields outside the layout are ignored."""
    from ..lighting.bundle import RequestBundle
    needs = RequestBundle.FIELDS if needs is None else needs
    arrays = _unpack_narrowed(msg.arrays)
    n = None
    for f in RequestBundle.FIELDS:
        a = arrays.get(f)
        if a is None:
            if f in needs and f not in RequestBundle.OPTIONAL:
                raise CodecError(f"a.{f}: missing from the request bundle")
            continue
        allowed = [np.dtype(RequestBundle.WIRE[f]).newbyteorder("<").str,
                   np.dtype(RequestBundle.DTYPES[f]).newbyteorder("<").str]
        if a.dtype.str not in allowed:
            raise CodecError(f"a.{f}: expected dtype {' or '.join(dict.fromkeys(allowed))}, got {a.dtype.str}")
        rows = a.shape[0]
        if n is None:
            n = rows
        if rows != n:
            raise CodecError(f"a.{f}: {rows} rows, other fields have {n}")
        if f in ("position", "normal", "wo", "shading_normal") and a.shape != (n, 3):
            raise CodecError(f"a.{f}: expected shape ({n}, 3), got {tuple(a.shape)}")
        if f == "uv" and a.shape != (n, 2):
            raise CodecError(f"a.{f}: expected shape ({n}, 2), got {tuple(a.shape)}")
        if f in ("material", "sample_id") and a.ndim != 1:
            raise CodecError(f"a.{f}: expected shape ({n},), got {tuple(a.shape)}")
    if n is None:
        raise CodecError(f"a: no request fields (the layout: {', '.join(RequestBundle.FIELDS)})")
    # Copies in the compute dtypes: the wire buffers are read-only and an op may work in place.
    # (Widened fields are fresh already; astype copies them once more, cheap beside the floats.)
    return {f: arrays[f].astype(RequestBundle.DTYPES[f]) for f in RequestBundle.FIELDS if f in arrays}
