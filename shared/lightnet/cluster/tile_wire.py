"""Tiles on the wire, both ends in one place: tile requests, rendered tile results, a job's stored tiles.

A request (coordinator -> renderer) is a signed msgpack ``[frame, index, x0, y0, x1, y1]``; a result
(renderer -> coordinator) a ``codec`` message of float64 layers (``rgb``, ``aov:{node}``) with the
frame in its meta; a stored tile (a job's finished tiles in Redis) the same in float32, as the EXR
it ends in, with its rectangle instead. Anyone who can write to the Redis can write a result, and
a renderer can fail half-way through one: a result is taken only if it decodes, names a tile of
this frame and carries finite arrays of the tile's shape; a bad one raises ``BadTileResult`` with
the tile it claims (if any), so the coordinator can dead-letter it and hand that tile out again.
"""

from __future__ import annotations

import msgpack
import numpy as np

from ..distribution.codec import Header, decode, encode
from ..distribution.integrity import sign, verify
# BadTileResult lives in errors.py; importable from here as before
from ..errors import BadTileResult, CodecError, IntegrityError, PermanentError
from ..render.renderer import Tile, TileResult

TILE_FIELD = b"t"          # the tile stream entry's field
AOV = "aov:"               # prefix of an AOV layer's array name
MAX_STORED_TILE_BYTES = 64 << 20


def tile_request(frame: int, tile: Tile) -> dict[bytes, bytes]:
    """The tile stream entry that asks for ``tile`` of ``frame``."""
    return {TILE_FIELD: sign(msgpack.packb([frame, tile.index, tile.x0, tile.y0, tile.x1, tile.y1]))}


def decode_tile_request(fields: dict, width: int, height: int) -> tuple[int, Tile]:
    """A (frame, tile) from a tile stream entry, checked against the camera."""
    raw = fields.get(TILE_FIELD)
    if not isinstance(raw, bytes) or len(raw) > 320:
        raise PermanentError("tile: expected a short msgpack array")
    try:
        raw = bytes(verify(raw, "tile"))
    except IntegrityError as exc:
        raise PermanentError(str(exc)) from None
    try:
        v = msgpack.unpackb(raw, max_array_len=8, max_map_len=0, max_str_len=0, max_bin_len=0)
    except Exception as exc:
        raise PermanentError(f"tile: not msgpack ({exc})") from None
    if not (isinstance(v, list) and len(v) == 6 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
        raise PermanentError("tile: expected [frame, index, x0, y0, x1, y1] integers")
    frame, i, x0, y0, x1, y1 = v
    if not (frame >= 0 and i >= 0 and 0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise PermanentError(f"tile: {v} outside the {width}x{height} image")
    return frame, Tile(i, x0, y0, x1, y1)


def _layers(res: TileResult, dtype=None) -> dict[str, np.ndarray]:
    aovs = {AOV + name: np.asarray(v, dtype=dtype) for name, v in res.aovs.items()}
    return {"rgb": np.asarray(res.rgb, dtype=dtype), **aovs}


def encode_tile_result(res: TileResult, frame: int, network: str, worker: str) -> bytes:
    """A rendered tile for the tile-result stream (float64, bit for bit what the renderer computed)."""
    t = res.tile
    meta = {"frame": frame, "index": t.index, "camera_rays": res.camera_rays, "requests": res.requests,
            "seconds": res.seconds, "worker": worker}
    return encode(Header("data", network, "renderer", f"tile:{t.index}"), _layers(res), meta)


def _int(meta: dict, key: str, default: int | None = None, index: int | None = None) -> int:
    """``meta[key]``, a non-negative integer, or BadTileResult (claiming tile ``index``)."""
    v = meta.get(key, default)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise BadTileResult(f"m.{key}: expected a non-negative integer, got {type(v).__name__}", index)
    return v


def decode_tile_result(raw, frame: int, tiles: dict[int, Tile], network: str, aov_names: set[str],
                       max_bytes: int) -> TileResult | None:
    """The checked result, or None for a late result of another frame."""
    try:
        msg = decode(raw, max_bytes)
    except CodecError as exc:
        raise BadTileResult(f"undecodable tile result: {exc}") from None
    meta = msg.meta
    if _int(meta, "frame") != frame:
        return None
    idx = _int(meta, "index")
    if idx not in tiles:
        raise BadTileResult(f"m.index: {idx} is not a tile of this frame (0 to {len(tiles) - 1})")
    h = msg.header
    if h.kind != "data" or h.network != network:
        raise BadTileResult(f"h: a {h.kind!r} message of network {h.network!r}, expected data of {network!r}", idx)
    tile = tiles[idx]
    want = (tile.height, tile.width, 3)
    layers = {"rgb": msg.arrays.get("rgb")}
    for name, a in msg.arrays.items():
        if name.startswith(AOV):
            if name[len(AOV):] not in aov_names:
                raise BadTileResult(f"a.{name}: not a node of this network", idx)
            layers[name] = a
    for name, a in layers.items():
        if a is None:
            raise BadTileResult(f"a.{name}: missing", idx)
        if a.shape != want or a.dtype.kind != "f":
            raise BadTileResult(f"a.{name}: expected float {want}, got {a.dtype.str} {a.shape}", idx)
        if not np.isfinite(a).all():
            raise BadTileResult(f"a.{name}: non-finite values", idx)
    seconds = meta.get("seconds", 0.0)
    if not isinstance(seconds, (int, float)) or isinstance(seconds, bool):
        raise BadTileResult("m.seconds: expected a number", idx)
    rays, requests = _int(meta, "camera_rays", 0, idx), _int(meta, "requests", 0, idx)
    return TileResult(tile, layers["rgb"], {k[len(AOV):]: v for k, v in layers.items() if k != "rgb"},
                      rays, requests, float(seconds))


def encode_stored_tile(res: TileResult, network: str) -> bytes:
    """A job's finished tile, kept in Redis until the job's image is written."""
    t = res.tile
    # float32, as the EXR they end in: half the Redis memory of a job's finished tiles
    meta = {"index": t.index, "x0": t.x0, "y0": t.y0, "x1": t.x1, "y1": t.y1, "camera_rays": res.camera_rays,
            "requests": res.requests}
    return encode(Header("data", network, "renderer", f"tile:{t.index}"), _layers(res, np.float32), meta)


def decode_stored_tile(raw, width: int, height: int) -> tuple[Tile, dict[str, np.ndarray]] | None:
    """The tile and its layers (``rgb``, ``aov:{node}``, each of the tile's shape) of a stored
    tile, or None for one that is damaged or lies outside the ``width`` x ``height`` image."""
    try:
        msg = decode(raw, MAX_STORED_TILE_BYTES)
        m = msg.meta
        tile = Tile(*(int(m[k]) for k in ("index", "x0", "y0", "x1", "y1")))
    except (CodecError, KeyError, ValueError, TypeError):
        return None
    if not (0 <= tile.x0 < tile.x1 <= width and 0 <= tile.y0 < tile.y1 <= height):
        return None
    want = (tile.height, tile.width, 3)
    if "rgb" not in msg.arrays or any(a.shape != want for a in msg.arrays.values()):
        return None
    return tile, msg.arrays
