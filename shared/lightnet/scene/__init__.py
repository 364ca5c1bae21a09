"""Scene description, validation and the compiled scene."""

from .description import SceneDesc, load_scene_file, parse_scene
from .scene import Scene, load_scene

__all__ = ["Scene", "SceneDesc", "load_scene", "load_scene_file", "parse_scene"]
