"""PNG output: exposure, then the sRGB transfer curve, 8 bits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


def to_srgb8(rgb: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    x = np.clip(np.nan_to_num(rgb * 2.0 ** exposure), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (s * 255 + 0.5).astype(np.uint8)


def write_png(path: str | Path, rgb: np.ndarray, exposure: float = 0.0) -> None:
    Image.fromarray(to_srgb8(rgb, exposure)).save(str(path))
