"""Scenes stored once in Redis by content hash: the scene file plus every mesh it references.

Workers fetch a scene into a local cache folder named by its hash and load it from there, so
relative mesh paths resolve as on the coordinator. Paths from Redis are checked: a stored file
may not escape its cache folder.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import msgpack
import redis

from .. import documents
from ..distribution import keys
from ..errors import ClusterError
from ..scene import Scene, load_scene
from ..scene.dependencies import digest, scene_files

MAX_SCENE_BYTES = 256 << 20
TTL_S = 7 * 24 * 3600
MAX_NAME = 255
_DONE = ".complete"  # marks a finished cache folder (fetch_scene); no scene file may take its name


def safe_relative_name(name: object) -> str:
    """``name`` if it is a safe relative POSIX path inside a scene folder, else ValueError saying why.

    The one rule for every scene file name that comes from outside (an upload, a stored record):
    not empty, at most 255 characters, no NUL, control characters or backslashes, not absolute, no
    empty, ``.`` or ``..`` parts (``a//b`` and ``./a`` are refused, not normalised: the name is the
    key the scene's paths are matched against)."""
    if not isinstance(name, str):
        raise ValueError(f"is not a string (a {type(name).__name__})")
    if not name:
        raise ValueError("is empty")
    if len(name) > MAX_NAME:
        raise ValueError(f"is longer than {MAX_NAME} characters")
    if any(c < " " or c == "\x7f" for c in name):
        raise ValueError("contains a NUL or control character")
    if "\\" in name:
        raise ValueError("contains a backslash (use / between folders)")
    if name.startswith("/"):
        raise ValueError("is an absolute path")
    parts = name.split("/")
    if any(p in ("", ".", "..") for p in parts):
        raise ValueError("has an empty, '.' or '..' part")
    if name == _DONE:
        raise ValueError(f"{_DONE!r} is reserved")
    return name


def name_conflicts(names: list[str]) -> list[tuple[str, str]]:
    """(name, why) for names that cannot all be files of one folder: a name that is another's folder
    (``a`` beside ``a/b``)."""
    given = set(names)
    folders = {"/".join(n.split("/")[:i]) for n in given for i in range(1, n.count("/") + 1)}
    return [(n, "is also a folder of another file") for n in sorted(given & folders)]


def put_files(r: redis.Redis, files: dict[str, bytes], main: str) -> str:
    """Store a scene's files unless a copy with the same hash is already there (its expiry is
    renewed); returns the hash."""
    d = digest(files, main)
    key = keys.scene(d)
    if not r.expire(key, TTL_S):
        r.set(key, msgpack.packb({"main": main, "files": files}, use_bin_type=True), ex=TTL_S)
    return d


def store_scene(r: redis.Redis, scene_path: Path) -> str:
    """Upload the scene file and every file it reads (``put_files``); returns the hash."""
    return put_files(r, scene_files(scene_path), Path(scene_path).name)


def renew(r: redis.Redis, d: str) -> None:
    """Keep stored scene ``d`` another ``TTL_S`` (a session about to publish it, as ``put_files``
    does for a scene stored again); ClusterError if it is not stored (any more)."""
    if not r.expire(keys.scene(d), TTL_S):
        raise ClusterError(f"scene {d[:12]}: not in Redis (expired, or Redis restarted)")


def is_hash(d: object) -> bool:
    return isinstance(d, str) and len(d) == 64 and all(c in "0123456789abcdef" for c in d)


@dataclass(frozen=True)
class StoredScene:
    """A scene as a cluster frame takes it: the hash it is stored under in the scene store (what a
    session publishes; workers fetch and load the files by it) and the loaded ``Scene`` (the
    coordinator's camera and tiles, the in-process renderer's geometry).

    A job makes one from the hash it names and the scene loaded from its fetched copy, so nothing
    reads or hashes the files again; ``upload`` makes one from a scene file (the CLI)."""

    digest: str
    scene: Scene

    def __post_init__(self) -> None:
        if not is_hash(self.digest):
            raise ClusterError(f"scene hash: expected 64 hex digits, got {documents.cut(repr(self.digest), 80)}")

    @classmethod
    def upload(cls, r: redis.Redis, scene_path: Path, scene: Scene | None = None) -> "StoredScene":
        """Store ``scene_path`` and every file it reads (``store_scene``: read and hashed once, here);
        ``scene`` is that file already loaded, else it is loaded here."""
        d = store_scene(r, scene_path)
        return cls(d, scene if scene is not None else load_scene(scene_path))


def stored_files(r: redis.Redis, d: str) -> tuple[str, dict[str, bytes]]:
    """The main file name and the files of stored scene ``d``; ClusterError if it is not stored
    or its record is malformed."""
    raw = r.get(keys.scene(d))
    if raw is None:
        raise ClusterError(f"scene {d[:12]}: not in Redis (expired, or Redis restarted)")
    if len(raw) > MAX_SCENE_BYTES:
        raise ClusterError(f"scene {d[:12]}: {len(raw)} bytes exceeds {MAX_SCENE_BYTES}")
    try:
        doc = msgpack.unpackb(raw, raw=False, max_bin_len=MAX_SCENE_BYTES, max_map_len=10000)
        main, files = doc["main"], doc["files"]
        well_formed = isinstance(main, str) and isinstance(files, dict) and main in files
    except Exception:
        well_formed = False
    if not well_formed:
        raise ClusterError(f"scene {d[:12]}: stored record is malformed")
    # the upload's rules, before anything hashes or writes the files (a worker, scene_intake)
    for name, data in files.items():
        try:
            safe_relative_name(name)
        except ValueError as exc:
            raise ClusterError(f"scene {d[:12]}: file name {documents.cut(repr(name), 80)} escapes the scene folder or "
                               f"is unsafe: it {exc}") from None
        if not isinstance(data, bytes):
            raise ClusterError(f"scene {d[:12]}: file {name!r} is not bytes (a {type(data).__name__})")
    bad = name_conflicts(list(files))
    if bad:
        raise ClusterError(f"scene {d[:12]}: file name {bad[0][0]!r} {bad[0][1]}")
    return main, files


def fetch_scene(r: redis.Redis, d: str, cache: Path | None = None) -> Path:
    """The local path of scene ``d``'s main file, downloading it into the cache if needed."""
    if not is_hash(d):
        raise ClusterError(f"scene hash: expected 64 hex digits, got {d!r}")
    from ..settings import CACHE  # LIGHTNET_CACHE, default $TMPDIR/lightnet-scenes
    root = Path(cache or CACHE.get()) / d
    done = root / _DONE
    if done.exists():
        return root / done.read_text()
    main, files = stored_files(r, d)
    if digest(files, main) != d:
        raise ClusterError(f"scene {d[:12]}: content does not match its hash")
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{d[:12]}-", dir=root.parent))
    try:
        for name, data in files.items():
            out = tmp / PurePosixPath(name)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(data)
        (tmp / _DONE).write_text(main)
        tmp.rename(root)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)  # never a stray temporary folder in the cache
        if not done.exists():
            raise
        # else another worker on this machine won the race: use its copy
    return root / done.read_text()
