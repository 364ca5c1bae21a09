"""Every file a scene reads, so a scene copied elsewhere (the cluster's scene store, an upload)
renders the same: meshes, an OBJ's MTL libraries, a Mitsuba XML's included files and textures.

A texture or MTL left behind would not fail: it would draw grey, a plausible wrong picture.
"""

from __future__ import annotations

from pathlib import Path

from .description import SceneDesc
from .meshes import mesh_companions


def scene_files_used(desc: SceneDesc) -> list[Path]:
    """Resolved paths of the files ``desc`` reads besides the scene file itself, each once."""
    out: list[Path] = []
    for s in desc.shapes:
        if s.file is not None:
            out.append(Path(s.file).resolve())
            out.extend(mesh_companions(Path(s.file)))
    out.extend(Path(p).resolve() for p in desc.extra_files)
    return list(dict.fromkeys(out))
