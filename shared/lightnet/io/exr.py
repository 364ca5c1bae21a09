"""OpenEXR files: the beauty image as RGB, each AOV as a layer ``<node>.R/G/B``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR


def write_exr(path: str | Path, rgb: np.ndarray, layers: dict[str, np.ndarray] | None = None) -> None:
    channels = {"RGB": np.ascontiguousarray(rgb, dtype=np.float32)}
    for name, img in (layers or {}).items():
        for i, c in enumerate("RGB"):
            channels[f"{name}.{c}"] = np.ascontiguousarray(img[..., i], dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


def read_exr(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The RGB image and every layer, as float64 (h, w, 3) arrays."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = {k: np.asarray(v.pixels, dtype=np.float64) for k, v in f.channels().items()}
    groups: dict[str, dict[str, np.ndarray]] = {}
    for k, v in ch.items():
        layer, _, c = k.rpartition(".")
        groups.setdefault(layer, {})[c] = v
    out = {}
    for layer, cs in groups.items():
        if all(c in cs for c in "RGB"):
            out[layer] = np.stack([cs["R"], cs["G"], cs["B"]], axis=-1)
    rgb = out.pop("", None)
    if rgb is None:
        raise ValueError(f"{path}: no RGB channels")
    return rgb, out
