"""A job's image: finished tiles kept in Redis while it renders, an EXR in the data directory after.

Tiles are stored in the wire format (``tile_wire``), so a tile read back is size- and dtype-checked
like any message. The partial image is the stored tiles placed on black.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path

import numpy as np

from ..io import read_exr, write_exr
from ..io.png import to_srgb8
from ..cluster.tile_wire import AOV, decode_stored_tile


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


def final_path(data_dir: Path, job_id: str) -> Path:
    """Where a finished job's EXR lives: ``jobs/{id}/image.exr`` in the data directory."""
    return Path(data_dir) / "jobs" / job_id / "image.exr"


def write_final(data_dir: Path, job_id: str, image: np.ndarray, aovs: dict) -> Path:
    """Write the job's ``final_path`` atomically (a reader never sees half a file)."""
    out = final_path(data_dir, job_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".image-", suffix=".exr", dir=out.parent)
    os.close(fd)
    write_exr(tmp, image, aovs or None)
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


def png_bytes(image: np.ndarray, exposure: float = 0.0) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(to_srgb8(image, exposure)).save(buf, format="PNG")
    return buf.getvalue()
