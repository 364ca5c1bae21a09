"""Every file a scene reads, so a scene copied elsewhere (the cluster's scene store, an upload)
renders the same: meshes, an OBJ's MTL libraries, a Mitsuba XML's included files and textures.

A texture or MTL left behind would not fail: it would draw grey, a plausible wrong picture.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from ..errors import ClusterError

from .description import SceneDesc
from .description import load_scene_file
from .meshes import mesh_companions, mtl_textures


def scene_files_used(desc: SceneDesc) -> list[Path]:
    """Resolved paths of the files ``desc`` reads besides the scene file itself, each once."""
    out: list[Path] = []
    for s in desc.shapes:
        if s.file is not None:
            out.append(Path(s.file).resolve())
            out.extend(mesh_companions(Path(s.file)))
            out.extend(mtl_textures(Path(s.file)))   # an MTL's map_Kd images
    out.extend(Path(p).resolve() for p in desc.extra_files)
    # Textures (scene/textures.py): a worker without them could not draw the scene.
    out.extend(Path(m.reflectance_texture.filename).resolve() for m in desc.materials.values()
               if getattr(m, "reflectance_texture", None) is not None and m.reflectance_texture.filename is not None)
    env = getattr(desc, "environment", None)
    if getattr(env, "filename", None) is not None:   # an envmap's image (scene/environment.py)
        out.append(Path(env.filename).resolve())
    return list(dict.fromkeys(out))


def scene_files(scene_path: Path) -> dict[str, bytes]:
    """The scene file and every file it reads (meshes, an OBJ's MTL, textures, XML includes), by
    path relative to the scene's folder: a worker missing one would draw a different picture."""
    scene_path = Path(scene_path).resolve()
    desc = load_scene_file(scene_path)
    base = scene_path.parent
    files = {scene_path.name: scene_path.read_bytes()}
    for p in scene_files_used(desc):
        try:
            files[p.relative_to(base).as_posix()] = p.read_bytes()
        except ValueError:
            raise ClusterError(f"{scene_path.name}: {p} is outside the scene's folder; only the files "
                               "beside or below the scene travel with it") from None
    return files


def digest(files: dict[str, bytes], main: str) -> str:
    h = hashlib.sha256(main.encode() + b"\0")
    for name in sorted(files):
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return h.hexdigest()
