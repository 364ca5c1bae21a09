"""Scene documents and references for tests and benchmarks: the checkout's folders, the Mitsuba
references beside it, an example scene read as a dict, at another camera resolution, written to a
folder. It imports no pytest, so bench/ scripts use it too (bench/tests_on_path.py). Not a library
function: a user sets the resolution in the scene file, and the coordinator's width/height override
derives a stored scene of its own (lightnet.jobs.intake)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "examples"
NETWORKS = REPO / "networks"
REFERENCE = REPO.parent / "shared" / "reference" / "cornell-box"
SCENES = REPO.parent / "shared" / "scenes"
CORNELL = EXAMPLES / "cornell-box" / "scene.yaml"
CAUSTICS = EXAMPLES / "caustics" / "scene.yaml"

# Mitsuba's own RMSE against the 8192-spp references (../shared/reference/README.md).
MITSUBA_RMSE = {
    "direct": {4: 0.0666, 16: 0.0430, 64: 0.0194, 256: 0.0101, 1024: 0.0059},
    "full": {4: 0.0827, 16: 0.0498, 64: 0.0229, 256: 0.0118, 1024: 0.0068},
}


def reference(name: str) -> np.ndarray:
    """The Mitsuba reference image ``name`` (``direct``, ``full``, ...) of the Cornell box, RGB."""
    from lightnet.io import read_exr
    path = REFERENCE / f"{name}.exr"
    assert path.exists(), f"reference image {path} missing: the tests need ../shared beside the checkout"
    return read_exr(path)[0]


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
