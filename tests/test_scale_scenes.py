"""The real scenes of ../shared/scenes end to end: Sponza's .serialized meshes against Mitsuba's
own PLY export of them, and the 262k-triangle Wooden Staircase rendered at 64x64."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import Scene, load_scene_file

SCENES = Path(__file__).resolve().parents[2] / "shared" / "scenes"
pytestmark = pytest.mark.skipif(not (SCENES / "staircase" / "scene.xml").exists(),
                                reason="../shared/scenes is not beside the checkout")


def test_sponza_xml_gives_mitsubas_own_triangles():
    desc = load_scene_file(SCENES / "sponza" / "scene.xml")
    sc = Scene(desc)
    manifest = json.loads((SCENES / "sponza" / "ply" / "manifest.json").read_text())
    assert len(sc.triangles) == manifest["total_triangles"]  # the light is an analytic sphere
    assert len(sc.sphere_radius) == 1 and sc.sphere_radius[0] == pytest.approx(0.1)
    for entry in manifest["shapes"][::6]:
        shape = sc.shape_names.index(entry["xml_id"])
        ours = sc.triangles[sc.tri_shape == shape]
        ply = trimesh.load(SCENES / "sponza" / "ply" / entry["file"], force="mesh", process=False)
        ref = np.asarray(ply.vertices)[np.asarray(ply.faces)]
        assert ours.shape == ref.shape
        np.testing.assert_allclose(ours, ref, atol=1e-5)  # Mitsuba wrote float32


def test_staircase_renders_at_64x64():
    desc = load_scene_file(SCENES / "staircase" / "scene.xml")
    desc.camera.width = desc.camera.height = 64
    sc = Scene(desc)
    assert len(sc.triangles) == 262_661 + 2  # the meshes and the rectangle light
    assert len(sc.shape_names) == 775
    # One mesh, checked vertex for vertex against an independent reader.
    first = sc.shape_names.index(next(n for n, s in zip(sc.shape_names, sc.desc.shapes)
                                      if s.file is not None and s.file.name == "Mesh000.obj"))
    ref = trimesh.load(SCENES / "staircase" / "models" / "Mesh000.obj", force="mesh", process=False)
    np.testing.assert_array_equal(sc.triangles[sc.tri_shape == first], np.asarray(ref.vertices)[np.asarray(ref.faces)])
    # pathtrace: the staircase's conductors and plastics are BSDF-library kinds (issue 21), which
    # direct refuses until it draws them (docs/materials.md)
    net = build_network(load_manifest("pathtrace"), sc, seed=0, threads=2)
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=1, seed=0, threads=2)).render().image
    net.close()
    assert img.shape == (64, 64, 3) and np.isfinite(img).all()
    lit = img.sum(axis=2) > 0
    assert 0.3 < lit.mean() < 1.0  # the room is lit where the light reaches; not a black or blank frame
