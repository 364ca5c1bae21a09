"""One table of scene readers by suffix (lightnet/scene/readers.py): load_scene_file, the CLI and
convert pick the reader there, and an unknown suffix or a mesh given as a scene says what is known."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from helpers.scene_docs import CORNELL, scene_doc, write_scene
from lightnet.errors import ValidationError
from lightnet.scene import load_scene_file
from lightnet.scene.readers import MESH_SUFFIXES, NATIVE_SUFFIXES, SCENE_READERS, is_mesh, scene_reader

KNOWN = ".yaml, .yml, .json for a lightnet scene; .xml for Mitsuba 0.6 or 3 XML"


def test_the_table():
    assert {s: r.format for s, r in SCENE_READERS.items()} == {
        ".yaml": "lightnet", ".yml": "lightnet", ".json": "lightnet", ".xml": "mitsuba"}
    assert NATIVE_SUFFIXES == (".yaml", ".yml", ".json")
    assert scene_reader("A/Scene.YML").format == "lightnet"   # any case
    assert is_mesh("bunny.PLY") and is_mesh("x.serialized") and not is_mesh("scene.yaml")
    assert set(MESH_SUFFIXES) == {".obj", ".ply", ".serialized"}


def test_every_suffix_of_a_document_reads_the_same_scene(tmp_path):
    ref = load_scene_file(CORNELL)
    (tmp_path / "s.JSON").write_text(json.dumps(scene_doc()))   # read as JSON, any case
    for p in (write_scene(tmp_path, scene_doc(), "s.yml"), tmp_path / "s.JSON"):
        desc = load_scene_file(p)
        assert [s.name for s in desc.shapes] == [s.name for s in ref.shapes]


def test_an_unknown_suffix_names_it_and_the_known_ones(tmp_path):
    p = tmp_path / "scene.txt"
    shutil.copy(CORNELL, p)
    with pytest.raises(ValidationError) as e:
        load_scene_file(p)
    assert str(e.value) == f"{p}: unknown scene file suffix '.txt' (known: {KNOWN})"
    shutil.copy(CORNELL, tmp_path / "scene")
    with pytest.raises(ValidationError, match=r"a scene file needs a suffix \(known: "):
        load_scene_file(tmp_path / "scene")
    # A path that is no file says that first, whatever its suffix (the document reader's words).
    with pytest.raises(ValidationError, match=r"cannot read scene file"):
        load_scene_file(tmp_path / "missing")


def test_a_mesh_given_as_a_scene_is_told_apart(tmp_path):
    with pytest.raises(ValidationError, match=r"a Wavefront OBJ mesh \(\.obj\) is not a scene: it goes in a mesh "
                                              r"shape's 'file' in a scene file"):
        load_scene_file(tmp_path / "bunny.obj")


def test_the_cli_and_convert_use_the_table(tmp_path):
    mesh = tmp_path / "bunny.ply"
    mesh.write_bytes(b"ply\n")
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(mesh), "-o", str(tmp_path / "x.exr")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "a PLY mesh (.ply) is not a scene" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "convert", str(CORNELL), "-o", str(tmp_path / "o.yaml")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "already a lightnet scene; convert reads the other formats (.xml)" in r.stderr
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "convert", str(tmp_path / "a.xml"), "-o",
                        str(tmp_path / "o.txt")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "the output must be a lightnet scene file (.yaml, .yml, .json)" in r.stderr
