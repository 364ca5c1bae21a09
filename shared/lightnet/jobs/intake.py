"""Scenes that arrive as content (an upload, an inline document), checked and stored by hash.

Nothing here reads a path on this machine that the sender chose: the scene's mesh paths must name
files that came with it. The files are validated in a private temporary folder with the same
loader as ``lightnet render`` (every problem with its path), then stored in the cluster's scene
store (``ln:scene:{sha256}``), where workers fetch them. ``SceneCache`` remembers what one process
took in or looked up (infos, derived resolutions, compiled scenes) for ``submit`` and the HTTP app.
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
from ..distribution.keys import scene as scene_key
from ..scene import Scene, load_scene, parse_scene
from ..scene.dependencies import scene_files_used
from ..scene.readers import NATIVE_SUFFIXES
from .limits import Limits
from ..cluster.scenestore import (fetch_scene, is_hash, name_conflicts, put_files, safe_relative_name,
                                  stored_files)

SCENE_SUFFIXES = NATIVE_SUFFIXES  # scene/readers.py: an uploaded scene is a lightnet document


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
    # The document is parsed once, here: the checks and the compile below take the parsed value
    # (parse_scene, Scene) instead of reading the copy written to the temporary folder again.
    doc = _parse(main, files[main])
    if width is not None or height is not None:
        cam = doc.get("camera") if isinstance(doc, dict) else None
        if isinstance(cam, dict):
            cam.update({k: v for k, v in (("width", width), ("height", height)) if v is not None})
            files = {**files, main: json.dumps(doc).encode()}  # JSON is YAML: the name may stay
            # a new document, parsed as the workers will read it: a value JSON spells differently
            # from YAML (.inf, a number as a key) must fail here, not on a worker
            doc = _parse(main, files[main])
    with tempfile.TemporaryDirectory(prefix="lightnet-upload-") as tmp:
        root = Path(tmp).resolve()
        for name, data in files.items():
            out = root / name
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(data)
        source = str(root / main)  # messages name it as load_scene_file would (then _private)
        try:
            desc = parse_scene(doc, (root / main).resolve().parent, source=source)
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
        try:   # meshes and what they read (an OBJ's MTL, its textures): reading an MTL may fail
            needed = scene_files_used(desc)
        except ValidationError as exc:
            raise ValidationError([_private(p, root) for p in exc.problems], "scene") from None
        except Exception as exc:  # noqa: BLE001 - an MTL the reader cannot read
            why = documents.cut(_private(f"{type(exc).__name__}: {exc}", root), 80)
            raise ValidationError([f"files: a mesh could not be loaded ({why})"], "scene") from None
        for p in needed:
            with suppress(ValueError):
                used.add(p.relative_to(root).as_posix())
        for name in sorted(set(files) - used):
            problems.append(f"files[{name!r}]: uploaded but not used by the scene")
        if problems:
            raise ValidationError(problems, "scene")
        try:
            scene = Scene(desc, source=source)  # meshes parse, the scene compiles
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


class SceneCache:
    """The scenes one process has seen, so a request reads and compiles a scene once: each stored
    scene's info, its derived resolutions, and the last few compiled (the memory estimate at
    submit wants the compiled scene an intake just built). A scene id names its content, which
    never changes; only whether Redis still holds it is checked on every use.

    Safe to share between threads: its tables are rebound, never mutated in place.
    """

    def __init__(self, r: redis.Redis, scene_dir: Path, compiled: int = 4, infos: int = 1000):
        self.r = r
        self.scene_dir = scene_dir  # where fetch_scene unpacks a stored scene to compile it
        self._max_compiled, self._max_infos = compiled, infos
        self._infos: dict[str, dict] = {}
        self._compiled: dict[str, Scene] = {}

    def intake(self, files: dict[str, bytes], main: str, limits: Limits, width: int | None = None,
               height: int | None = None) -> dict:
        """``intake``, keeping the compiled scene."""
        return intake(self.r, files, main, limits, width, height, self.keep)

    def info(self, scene_id: str) -> dict | None:
        """``scene_info``, remembered."""
        return self._remember(scene_id, lambda: scene_info(self.r, scene_id))

    def derive(self, scene_id: str, limits: Limits, width: int | None, height: int | None) -> dict:
        """``derive``, remembered (same content in, same scene out); KeyError if not stored."""
        return self._remember(f"{scene_id}@{width}x{height}",
                              lambda: derive(self.r, scene_id, limits, width, height, self.keep))

    def compiled(self, scene_id: str) -> Scene:
        """Stored scene ``scene_id`` compiled: the one an intake kept, else compiled now and kept."""
        scene = self._compiled.get(scene_id)
        if scene is None:
            scene = load_scene(fetch_scene(self.r, scene_id, self.scene_dir))
            self.keep(scene_id, scene)
        return scene

    def keep(self, scene_id: str, scene: Scene) -> None:
        """Keep a compiled scene (the last few)."""
        kept = list(self._compiled.items())[-(self._max_compiled - 1):] if self._max_compiled > 1 else []
        self._compiled = {**dict(kept), scene_id: scene}

    def _remember(self, key: str, make: Callable[[], dict | None]) -> dict | None:
        info = self._infos.get(key)
        if info is not None and self.r.exists(scene_key(info["id"])):
            return info
        info = make()
        if info is not None:
            # a new table, not one changed in place (another thread may be reading it)
            self._infos = {key: info} if len(self._infos) >= self._max_infos else {**self._infos, key: info}
        return info
