"""OpenEXR files: the beauty image as RGB, each AOV as a layer ``<node>.R/G/B``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR


def write_exr(path: str | Path, rgb: np.ndarray, layers: dict[str, np.ndarray] | None = None,
              metadata: dict[str, str | int | float] | None = None) -> None:
    """``metadata`` (``{"spp": 16, "network": "gi"}``) goes into the header as ``lightnet:KEY``
    attributes, read back by ``read_exr_metadata``: 32-bit integers and floats as such (OpenEXR's
    attributes are 32-bit), anything else, a 63-bit seed included, as a string."""
    channels = {"RGB": np.ascontiguousarray(rgb, dtype=np.float32)}
    for name, img in (layers or {}).items():
        for i, c in enumerate("RGB"):
            channels[f"{name}.{c}"] = np.ascontiguousarray(img[..., i], dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (metadata or {}).items():
        if isinstance(v, int) and not isinstance(v, bool) and -2**31 <= v < 2**31:
            header[f"lightnet:{k}"] = v
        elif isinstance(v, float):
            header[f"lightnet:{k}"] = v          # a float attribute (32-bit): times, not identities
        else:
            header[f"lightnet:{k}"] = str(v)
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


def read_exr_metadata(path: str | Path) -> dict[str, str | float]:
    """The ``lightnet:KEY`` header attributes ``write_exr`` wrote, by KEY."""
    with OpenEXR.File(str(path)) as f:
        return {k.removeprefix("lightnet:"): v for k, v in f.header().items() if k.startswith("lightnet:")}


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
