"""The renderer: screen sampling, camera paths through specular chains, requests to the lighting network."""

from .renderer import RenderResult, Renderer, RenderSettings
from .tiles import Tile, make_tiles

__all__ = ["RenderResult", "RenderSettings", "Renderer", "Tile", "make_tiles"]
