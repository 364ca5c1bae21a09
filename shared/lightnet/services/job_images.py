"""A job's image: finished tiles kept in Redis while it renders, an EXR in the data directory after.

Tiles are stored in the wire format (``codec``), so a tile read back is size- and dtype-checked like
any message. The partial image is the stored tiles placed on black.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np

from ..distribution.codec import Header, decode, encode
from ..errors import CodecError
from ..io import read_exr, write_exr
from ..io.png import to_srgb8
from ..render.renderer import TileResult

MAX_TILE_BYTES = 64 << 20


def encode_tile(res: TileResult, network: str) -> bytes:
    t = res.tile
    # float32, as the EXR they end in: half the Redis memory of a job's finished tiles
    arrays = {"rgb": np.asarray(res.rgb, dtype=np.float32),
              **{f"aov:{k}": np.asarray(v, dtype=np.float32) for k, v in res.aovs.items()}}
    meta = {"index": t.index, "x0": t.x0, "y0": t.y0, "x1": t.x1, "y1": t.y1, "camera_rays": res.camera_rays,
            "requests": res.requests}
    return encode(Header("data", network, "renderer", f"tile:{t.index}"), arrays, meta)


def assemble(blobs: dict[int, bytes], width: int, height: int, layers: list[str]) -> tuple[np.ndarray, dict]:
    """The image and AOV layers of the stored tiles (black where a tile is missing)."""
    image = np.zeros((height, width, 3))
    aovs = {n: np.zeros((height, width, 3)) for n in layers}
    for blob in blobs.values():
        try:
            msg = decode(blob, MAX_TILE_BYTES)
            m = msg.meta
            x0, y0, x1, y1 = (int(m[k]) for k in ("x0", "y0", "x1", "y1"))
            if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
                continue
            image[y0:y1, x0:x1] = msg.arrays["rgb"]
            for n in layers:
                a = msg.arrays.get(f"aov:{n}")
                if a is not None:
                    aovs[n][y0:y1, x0:x1] = a
        except (CodecError, KeyError, ValueError, TypeError):
            continue  # only this coordinator writes tiles; a damaged one stays black
    return image, aovs


def job_dir(data_dir: Path, job_id: str) -> Path:
    return Path(data_dir) / "jobs" / job_id


def write_final(data_dir: Path, job_id: str, image: np.ndarray, aovs: dict) -> Path:
    """Write ``jobs/{id}/image.exr`` atomically (a reader never sees half a file)."""
    d = job_dir(data_dir, job_id)
    d.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".image-", suffix=".exr", dir=d)
    os.close(fd)
    write_exr(tmp, image, aovs or None)
    out = d / "image.exr"
    os.replace(tmp, out)
    return out


def read_final(data_dir: Path, job_id: str) -> tuple[np.ndarray, dict] | None:
    p = job_dir(data_dir, job_id) / "image.exr"
    if not p.is_file():
        return None
    return read_exr(p)


def exr_bytes(image: np.ndarray, aovs: dict | None = None) -> bytes:
    fd, tmp = tempfile.mkstemp(suffix=".exr")
    os.close(fd)
    try:
        write_exr(tmp, image, aovs or None)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


def png_bytes(image: np.ndarray, exposure: float = 0.0) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(to_srgb8(image, exposure)).save(buf, format="PNG")
    return buf.getvalue()
