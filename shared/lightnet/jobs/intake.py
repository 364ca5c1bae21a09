"""Scenes that arrive as content (an upload, an inline document), checked and stored by hash.

Nothing here reads a path on this machine that the sender chose: the scene's mesh paths must name
files that came with it. The files are validated in a private temporary folder with the same
loader as ``lightnet render`` (every problem with its path), then stored in the cluster's scene
store (``ln:scene:{sha256}``), where workers fetch them.
"""

from __future__ import annotations

import json
import tempfile
from contextlib import suppress
from pathlib import Path
from typing import Callable

import redis

from .. import documents
from ..errors import ClusterError, ValidationError
from ..scene import Scene, load_scene, load_scene_file
from ..scene.dependencies import scene_files_used
from .limits import Limits
from ..cluster.scenestore import is_hash, name_conflicts, put_files, safe_relative_name, stored_files

SCENE_SUFFIXES = (".yaml", ".yml", ".json")


def _check_name(name: str, field: str, problems: list[str]) -> None:
    try:
        safe_relative_name(name)
    except ValueError as exc:
        problems.append(f"{field}: {documents.cut(repr(name), 80)} is not a relative path inside the scene "
                        f"folder: it {exc}")


def _field(name: str, main: str) -> str:
    return "scene" if name == main else f"files[{name!r}]"


def _private(text: str, root: Path) -> str:
    """A message about the upload with its private temporary folder replaced by relative names."""
    return text.replace(str(root) + "/", "").replace(str(root), ".")


def _parse(main: str, text: bytes):
    """The uploaded scene document, read as the scene file is (aliases, depth, duplicate keys,
    UTF-8; JSON by the same suffix rule): network input never reaches a plain YAML loader."""
    return documents.parse_document(text, "scene", "scene", documents.is_json(main))


def intake(r: redis.Redis, files: dict[str, bytes], main: str, limits: Limits,
           width: int | None = None, height: int | None = None,
           keep: Callable[[str, Scene], object] | None = None) -> dict:
    """Validate ``files`` (``main`` is the scene document), store them; returns the scene's info.

    ``width``/``height`` override the camera's resolution (a new scene, with its own hash).
    ``keep(id, scene)`` is given the Scene compiled to check it, for a caller that needs it next
    (compiling builds the ray tracer: not something to do twice per request).
    Raises ValidationError (every problem with its path) or LimitError.
    """
    problems: list[str] = []
    _check_name(main, "scene", problems)
    if not main.lower().endswith(SCENE_SUFFIXES):
        problems.append(f"scene: file name {main!r} must end in .yaml, .yml or .json")
    for name in files:
        if name != main:
            _check_name(name, f"files[{name!r}]", problems)
    for name, why in name_conflicts(list(files)):
        problems.append(f"{_field(name, main)}: {documents.cut(repr(name), 80)} {why}: a name cannot be both a "
                        "file and a folder")
    if problems:
        raise ValidationError(problems, "scene")
    limits.check_size("max_scene_bytes", "scene", len(files[main]))
    limits.check_size("max_upload_bytes", "upload", sum(len(v) for v in files.values()))
    limits.check_value("max_meshes", "files", len(files) - 1)
    doc = _parse(main, files[main])
    if width is not None or height is not None:
        cam = doc.get("camera") if isinstance(doc, dict) else None
        if isinstance(cam, dict):
            cam.update({k: v for k, v in (("width", width), ("height", height)) if v is not None})
            files = {**files, main: json.dumps(doc).encode()}  # JSON is YAML: the name may stay
    with tempfile.TemporaryDirectory(prefix="lightnet-upload-") as tmp:
        root = Path(tmp).resolve()
        for name, data in files.items():
            out = root / name
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(data)
        try:
            desc = load_scene_file(root / main)
        except ValidationError as exc:
            raise ValidationError([_private(p, root) for p in exc.problems], "scene") from None
        used = {main}
        for i, s in enumerate(desc.shapes):
            if s.file is None:
                continue
            p = Path(s.file).resolve()
            try:
                rel = p.relative_to(root).as_posix()
            except ValueError:
                rel = None
            if rel is None or rel not in files:
                problems.append(f"shapes[{i}].file: must name one of the uploaded files (a path relative "
                                f"to the scene), got {str(s.file) if rel is None else rel!r}")
        if problems:  # before reading any mesh (for its MTL libraries): one may be outside the upload
            raise ValidationError(problems, "scene")
        for p in scene_files_used(desc):  # meshes and what they read (an OBJ's MTL, its textures)
            with suppress(ValueError):
                used.add(p.relative_to(root).as_posix())
        for name in sorted(set(files) - used):
            problems.append(f"files[{name!r}]: uploaded but not used by the scene")
        if problems:
            raise ValidationError(problems, "scene")
        try:
            scene = load_scene(root / main)  # meshes parse, the scene compiles
        except ValidationError as exc:
            raise ValidationError([_private(p, root) for p in exc.problems], "scene") from None
        except Exception as exc:  # noqa: BLE001 - a mesh the mesh loader cannot read
            why = documents.cut(_private(f"{type(exc).__name__}: {exc}", root), 80)
            raise ValidationError([f"files: a mesh could not be loaded ({why})"], "scene") from None
    d = put_files(r, files, main)
    if keep is not None:
        keep(d, scene)
    return _info(d, main, files, doc)


def _info(d: str, main: str, files: dict[str, bytes], doc) -> dict:
    cam = doc.get("camera", {}) if isinstance(doc, dict) else {}
    shapes = doc.get("shapes", []) if isinstance(doc, dict) else []
    return {"id": d, "main": main, "bytes": sum(len(v) for v in files.values()),
            "files": [{"name": n, "bytes": len(files[n])} for n in [main] + sorted(set(files) - {main})],
            "camera": {"width": int(cam.get("width", 0)), "height": int(cam.get("height", 0))},
            "shapes": len(shapes) if isinstance(shapes, list) else 0, "meshes": len(files) - 1}


def _stored(r: redis.Redis, d: str) -> tuple[str, dict[str, bytes]] | None:
    """``scenestore.stored_files``, with None for a scene that is not stored (a malformed record
    is as good as none)."""
    try:
        return stored_files(r, d) if is_hash(d) else None
    except ClusterError:
        return None


def scene_info(r: redis.Redis, d: str) -> dict | None:
    """What ``intake`` answered for stored scene ``d`` (None if unknown)."""
    got = _stored(r, d)
    if got is None:
        return None
    main, files = got
    try:
        doc = _parse(main, files[main])
    except ValidationError:
        doc = {}
    return _info(d, main, files, doc)


def derive(r: redis.Redis, d: str, limits: Limits, width: int | None, height: int | None,
           keep: Callable[[str, Scene], object] | None = None) -> dict:
    """Stored scene ``d`` at another resolution (stored as its own scene; ``keep`` as in ``intake``)."""
    got = _stored(r, d)
    if got is None:
        raise KeyError(d)
    main, files = got
    return intake(r, files, main, limits, width, height, keep)
