"""Scene documents for tests and benchmarks: an example scene read as a dict, at another camera
resolution, written to a folder. It imports no pytest, so bench/ scripts use it too (tests/ on
sys.path). Not a library function: a user sets the resolution in the scene file, and the
coordinator's width/height override derives a stored scene of its own (services.scene_intake.derive)."""

from __future__ import annotations

from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"
CAUSTICS = REPO / "examples" / "caustics" / "scene.yaml"


def scene_doc(src: Path = CORNELL, width: int | None = None, height: int | None = None) -> dict:
    """The scene document at ``src``, freshly parsed (callers may change it); with ``width``, its
    camera is ``width`` x ``height`` (square when ``height`` is left out)."""
    doc = yaml.safe_load(src.read_text())
    if width is not None:
        doc["camera"]["width"], doc["camera"]["height"] = width, height or width
    return doc


def write_scene(folder: Path, doc: dict, name: str = "scene.yaml") -> Path:
    p = folder / name
    p.write_text(yaml.safe_dump(doc))
    return p


def scene_file(folder: Path, width: int = 32, name: str = "scene.yaml", *, height: int | None = None,
               src: Path = CORNELL) -> Path:
    """``src`` (the Cornell box) at ``width`` x ``height`` written as ``folder/name``; meshes it
    names must sit in ``folder`` too (paths stay inside the scene's folder)."""
    return write_scene(folder, scene_doc(src, width, height), name)
