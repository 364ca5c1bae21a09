"""Scene readers by suffix: the one table of the files lightnet reads as a scene, and of the mesh
files a scene's shapes may name.

``load_scene_file`` (so ``lightnet render``, ``lightnet submit``'s upload and the workers) picks
its reader here; ``lightnet convert`` reads what a reader translates and writes a native one;
the job intake accepts the native suffixes (an upload is a lightnet document). A new format is
one reader and one row. Each reader gives a ``SceneSource``: a lightnet scene document, the
folder its mesh paths are relative to, and what reading it approximated; ``parse_scene`` checks
the document whatever it came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from ..documents import read_document, shown
from ..errors import ValidationError


@dataclass
class SceneSource:
    """A scene file read into a lightnet scene document (not yet checked: ``parse_scene`` does)."""

    doc: Any
    base_dir: Path                                          # the folder mesh paths are relative to
    files: list[Path] = field(default_factory=list)         # read besides the meshes (includes, textures)
    warnings: list[str] = field(default_factory=list)       # what the translation approximated or skipped


@dataclass(frozen=True)
class SceneReader:
    """How files of one format become a ``SceneSource``."""

    format: str                            # "lightnet", "mitsuba": what ``lightnet convert`` and messages name
    description: str                       # for messages: ".xml for Mitsuba 0.6 or 3 XML"
    read: Callable[[Path], SceneSource]
    native: bool = False                   # lightnet's own document: what convert writes and uploads are


def _read_lightnet(path: Path) -> SceneSource:
    return SceneSource(read_document(path, "scene"), path.resolve().parent)


def _read_mitsuba(path: Path) -> SceneSource:
    from .mitsuba_xml import read_mitsuba  # loaded only for an XML scene

    ms = read_mitsuba(path)
    return SceneSource(ms.doc, ms.base_dir, list(ms.files), list(ms.warnings))


_LIGHTNET = SceneReader("lightnet", "a lightnet scene", _read_lightnet, native=True)

SCENE_READERS: dict[str, SceneReader] = {
    ".yaml": _LIGHTNET,
    ".yml": _LIGHTNET,
    ".json": _LIGHTNET,   # read as JSON (documents.is_json): the same document
    ".xml": SceneReader("mitsuba", "Mitsuba 0.6 or 3 XML", _read_mitsuba),
}

# Mesh files a shape's ``file`` may name (scene/meshes.py reads them); never a scene by themselves.
MESH_SUFFIXES: dict[str, str] = {".obj": "Wavefront OBJ", ".ply": "PLY", ".serialized": "Mitsuba .serialized"}

# The suffixes of lightnet's own scene documents, in the order messages list them.
NATIVE_SUFFIXES: tuple[str, ...] = tuple(s for s, r in SCENE_READERS.items() if r.native)


def known_scene_suffixes() -> str:
    """The readable scene suffixes by format, for messages: ``.yaml, .yml, .json for a lightnet scene; ...``."""
    by: dict[SceneReader, list[str]] = {}
    for suffix, reader in SCENE_READERS.items():
        by.setdefault(reader, []).append(suffix)
    return "; ".join(f"{', '.join(s)} for {r.description}" for r, s in by.items())


def is_mesh(path: str | Path) -> bool:
    """Whether ``path`` names a mesh file (by its suffix, any case)."""
    return Path(path).suffix.lower() in MESH_SUFFIXES


def scene_reader(path: str | Path) -> SceneReader:
    """The reader of scene file ``path`` by its suffix (any case); ValidationError naming the suffix
    and the known ones otherwise, and saying so when ``path`` is a mesh rather than a scene."""
    path = Path(path)
    suffix = path.suffix.lower()
    reader = SCENE_READERS.get(suffix)
    if reader is not None:
        return reader
    if suffix in MESH_SUFFIXES:
        # the lines that wrap it, to paste into a scene file beside it (docs/scene-format.md)
        why = (f"a {MESH_SUFFIXES[suffix]} mesh ({suffix}) is not a scene: it goes in a mesh shape's 'file' "
               f"in a scene file (.yaml) beside it,\n    shapes:\n      - type: mesh\n        file: {path.name}\n"
               f"  with a camera, materials and an emitter (docs/scene-format.md; known scene suffixes: "
               f"{known_scene_suffixes()})")
    else:
        what = f"unknown scene file suffix {shown(path.suffix)}" if path.suffix else "a scene file needs a suffix"
        why = f"{what} (known: {known_scene_suffixes()})"
    raise ValidationError([why], str(path))


def read_scene_source(path: str | Path) -> SceneSource:
    """Scene file ``path`` read by the reader its suffix names (not yet checked)."""
    path = Path(path)
    if path.suffix.lower() not in {**SCENE_READERS, **MESH_SUFFIXES} and not path.is_file():
        # A folder, a device or a missing path: the document reader says which, as it does for any
        # document, before a suffix matters.
        return _read_lightnet(path)
    return scene_reader(path).read(path)
