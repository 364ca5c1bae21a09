"""A job's image: finished tiles kept in Redis while it renders, an EXR in the data directory after.

Tiles are stored in the wire format (``tile_wire``), so a tile read back is size- and dtype-checked
like any message. The partial image is the stored tiles placed on black.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path
from typing import Iterable

import numpy as np

from ..io import read_exr, write_exr
from ..io.png import to_srgb8
from ..cluster.tile_wire import AOV, decode_stored_tile
from ..errors import LightnetError
from .store import check_job_id


def assemble(blobs: dict[int, bytes], width: int, height: int, layers: list[str]) -> tuple[np.ndarray, dict]:
    """The image and AOV layers of the stored tiles (black where a tile is missing)."""
    image = np.zeros((height, width, 3))
    aovs = {n: np.zeros((height, width, 3)) for n in layers}
    for blob in blobs.values():
        stored = decode_stored_tile(blob, width, height)
        if stored is None:
            continue  # only this coordinator writes tiles; a damaged one stays black
        t, arrays = stored
        image[t.y0:t.y1, t.x0:t.x1] = arrays["rgb"]
        for n in layers:
            a = arrays.get(AOV + n)
            if a is not None:
                aovs[n][t.y0:t.y1, t.x0:t.x1] = a
    return image, aovs


def assemble_streamed(blobs: Iterable[bytes], width: int, height: int, layers: list[str],
                      dtype=np.float32) -> tuple[np.ndarray, dict]:
    """``assemble`` over tiles that arrive one at a time (``JobStore.iter_tiles``), into ``dtype``
    arrays: the stored tiles are float32, so float32 holds them exactly at half the memory, and
    no more than one tile's bytes are held besides the image."""
    image = np.zeros((height, width, 3), dtype)
    aovs = {n: np.zeros((height, width, 3), dtype) for n in layers}
    for blob in blobs:
        stored = decode_stored_tile(blob, width, height)
        if stored is None:
            continue
        t, arrays = stored
        image[t.y0:t.y1, t.x0:t.x1] = arrays["rgb"]
        for n in layers:
            a = arrays.get(AOV + n)
            if a is not None:
                aovs[n][t.y0:t.y1, t.x0:t.x1] = a
    return image, aovs


STRIP_ROWS = 256


def preview_scale(width: int, height: int, max_side: int | None) -> int:
    """The integer factor a ``width`` x ``height`` image is shrunk by to fit ``max_side`` (1: not)."""
    if not max_side or max(width, height) <= max_side:
        return 1
    return -(-max(width, height) // max_side)


def preview_png(blobs: Iterable[bytes], width: int, height: int, layer: str | None = None,
                exposure: float = 0.0, max_side: int | None = None) -> bytes:
    """The sRGB PNG of the stored tiles (black where one is missing), built tile by tile.

    At full size (``max_side`` None or not smaller) it is byte for byte the PNG of ``assemble``'s
    image: each tile goes through the same per-pixel ``to_srgb8`` in float64, into one uint8
    picture (3 bytes a pixel, not ``assemble``'s 24 plus the conversion's temporaries). Larger
    than ``max_side`` it is shrunk by an integer factor, each output pixel the mean of its block
    in linear light (partial blocks at the edges: the mean of what they cover)."""
    f = preview_scale(width, height, max_side)
    name = "rgb" if layer is None else AOV + layer
    if f == 1:
        out = np.zeros((height, width, 3), np.uint8)
    else:
        hs, ws = -(-height // f), -(-width // f)
        acc = np.zeros((hs, ws, 3))
        # pixels per output block: f x f but at the right and bottom edges
        count = np.outer(np.minimum(f, height - f * np.arange(hs)), np.minimum(f, width - f * np.arange(ws)))
    for blob in blobs:
        stored = decode_stored_tile(blob, width, height)
        if stored is None or name not in stored[1]:
            continue
        t, arrays = stored
        a = arrays[name].astype(np.float64)
        if f == 1:
            out[t.y0:t.y1, t.x0:t.x1] = to_srgb8(a, exposure)
            continue
        # the tile's part of each block it touches (a block may span tiles: the parts add up)
        ys = [i for i in range(t.height) if i == 0 or (t.y0 + i) % f == 0]
        xs = [i for i in range(t.width) if i == 0 or (t.x0 + i) % f == 0]
        part = np.add.reduceat(np.add.reduceat(a, ys, axis=0), xs, axis=1)
        oy, ox = t.y0 // f, t.x0 // f
        acc[oy:oy + len(ys), ox:ox + len(xs)] += part
    if f != 1:
        out = to_srgb8(acc / count[:, :, None], exposure)
    return png_bytes_srgb8(out)


def png_bytes_srgb8(pixels: np.ndarray) -> bytes:
    """A PNG of sRGB bytes as they are."""
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return buf.getvalue()


def final_path(data_dir: Path, job_id: str) -> Path:
    """Where a finished job's EXR lives: ``jobs/{id}/image.exr`` in the data directory. Built only
    from a valid job id (``store.check_job_id``: a LightnetError otherwise) and resolved inside the
    data directory's ``jobs`` folder, so no id read from Redis can name a file elsewhere."""
    root = (Path(data_dir) / "jobs").resolve()
    out = (root / check_job_id(job_id) / "image.exr").resolve()
    if not out.is_relative_to(root):  # a symlinked job folder pointing out of the data directory
        raise LightnetError(f"job {job_id}: its image path leaves the data directory")
    return out


def write_final(data_dir: Path, job_id: str, image: np.ndarray, aovs: dict,
                metadata: dict | None = None) -> Path:
    """Write the job's ``final_path`` atomically (a reader never sees half a file); ``metadata``
    goes into its header as ``lightnet:KEY`` attributes (``io.write_exr``)."""
    out = final_path(data_dir, job_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".image-", suffix=".exr", dir=out.parent)
    os.close(fd)
    write_exr(tmp, image, aovs or None, metadata=metadata)
    os.replace(tmp, out)
    return out


def read_final(data_dir: Path, job_id: str) -> tuple[np.ndarray, dict] | None:
    p = final_path(data_dir, job_id)
    return read_exr(p) if p.is_file() else None


def exr_bytes(image: np.ndarray, aovs: dict | None = None) -> bytes:
    fd, tmp = tempfile.mkstemp(suffix=".exr")
    os.close(fd)
    try:
        write_exr(tmp, image, aovs or None)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


def png_bytes(image: np.ndarray, exposure: float = 0.0, max_side: int | None = None) -> bytes:
    """The sRGB PNG of a float image; shrunk as ``preview_png`` shrinks when past ``max_side``."""
    f = preview_scale(image.shape[1], image.shape[0], max_side)
    if f > 1:
        h, w = image.shape[:2]
        hs, ws = -(-h // f), -(-w // f)
        pad = np.zeros((hs * f, ws * f, 3))
        cnt = np.zeros((hs * f, ws * f, 1))
        pad[:h, :w], cnt[:h, :w] = image, 1.0
        image = pad.reshape(hs, f, ws, f, 3).sum(axis=(1, 3)) / cnt.reshape(hs, f, ws, f, 1).sum(axis=(1, 3))
    # in strips of rows: to_srgb8's float64 temporaries are a strip's, not the whole image's
    out = np.empty(image.shape, np.uint8)
    for y in range(0, image.shape[0], STRIP_ROWS):
        out[y:y + STRIP_ROWS] = to_srgb8(np.asarray(image[y:y + STRIP_ROWS], np.float64), exposure)
    return png_bytes_srgb8(out)
