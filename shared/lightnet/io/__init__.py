"""Image output: OpenEXR (linear float32, optional AOV layers) and PNG (sRGB)."""

from .exr import read_exr, write_exr
from .png import write_png

__all__ = ["read_exr", "write_exr", "write_png"]
