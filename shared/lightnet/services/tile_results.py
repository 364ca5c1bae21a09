"""Tile results read back by the coordinator, checked before a pixel of them reaches the image.

Anyone who can write to the Redis can write to the tile-result stream, and a renderer can fail
half-way through writing one: a result is taken only if it decodes, names a tile of this frame,
and carries finite arrays of the tile's shape. A bad one raises ``BadTileResult`` with the tile it
claims (if any), so the coordinator can dead-letter it and hand that tile out again.
"""

from __future__ import annotations

import numpy as np

from ..distribution.codec import decode
from ..errors import CodecError
from ..render.renderer import Tile, TileResult


class BadTileResult(Exception):
    """A tile result that cannot be used; ``index`` is the tile it claims to be, or None."""

    def __init__(self, reason: str, index: int | None = None):
        super().__init__(reason)
        self.index = index


def _int(meta: dict, key: str, default: int | None = None) -> int:
    v = meta.get(key, default)
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise BadTileResult(f"m.{key}: expected a non-negative integer, got {type(v).__name__}")
    return v


def read_tile_result(raw, frame: int, tiles: dict[int, Tile], network: str, aov_names: set[str],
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
        if name.startswith("aov:"):
            if name[4:] not in aov_names:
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
    try:
        rays, requests = _int(meta, "camera_rays", 0), _int(meta, "requests", 0)
    except BadTileResult as exc:
        raise BadTileResult(str(exc), idx) from None
    return TileResult(tile, layers["rgb"], {k[4:]: v for k, v in layers.items() if k != "rgb"},
                      rays, requests, float(seconds))
