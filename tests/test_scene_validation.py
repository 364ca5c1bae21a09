"""Scene files: every problem reported with its path; the example is the reference scene 1:1."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers.scene_docs import EXAMPLES, REFERENCE, scene_doc, write_scene
from lightnet.errors import ValidationError
from lightnet.scene import load_scene, load_scene_file


def problems_of(tmp_path, doc) -> list[str]:
    with pytest.raises(ValidationError) as e:
        load_scene(write_scene(tmp_path, doc))
    return e.value.problems


def test_example_loads(cornell_scene):
    assert cornell_scene.camera.width == 256
    assert len(cornell_scene.triangles) == 6 * 2 + 2 * 12
    assert cornell_scene.area_lights.count == 2


def test_example_is_reference_scene_one_to_one():
    ref_path = REFERENCE / "scene.json"
    assert ref_path.exists(), f"{ref_path} missing: the tests need ../shared beside the checkout"
    ref = json.loads(ref_path.read_text())
    desc = load_scene_file(EXAMPLES / "cornell-box" / "scene.yaml")
    np.testing.assert_array_equal(desc.camera.to_world, np.array(ref["sensor"]["to_world"]["matrix"]))
    assert desc.camera.fov == ref["sensor"]["fov"]
    by_name = {s.name: s for s in desc.shapes}
    for name, s in by_name.items():
        r = ref[name]
        assert s.type == r["type"]
        np.testing.assert_array_equal(s.to_world, np.array(r["to_world"]["matrix"]))
        np.testing.assert_array_equal(desc.materials[s.material].reflectance, ref[r["bsdf"]["id"]]["reflectance"]["value"])
        if "emitter" in r:
            np.testing.assert_array_equal(s.radiance, r["emitter"]["radiance"]["value"])
        else:
            assert s.radiance is None


def test_unknown_keys_and_wrong_types_are_each_reported(tmp_path):
    doc = scene_doc()
    doc["shapes"][3]["colour"] = "red"
    doc["shapes"][2]["to_world"] = "identity"
    doc["camera"]["fov"] = "wide"
    doc["materials"]["white"]["reflectance"] = [0.5, "x", 0.5]
    probs = problems_of(tmp_path, doc)
    text = "\n".join(probs)
    assert "shapes[3].colour: unknown key" in text
    assert "shapes[2].to_world: expected a 4x4 matrix" in text
    assert "camera.fov: expected a number" in text
    assert "materials.white.reflectance: expected numbers" in text
    assert len(probs) == 4


def test_non_invertible_matrix(tmp_path):
    doc = scene_doc()
    doc["shapes"][3]["to_world"] = [[1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    assert problems_of(tmp_path, doc) == ["shapes[3].to_world: not invertible"]


def test_negative_radiance_and_nan(tmp_path):
    doc = scene_doc()
    doc["shapes"][0]["emitter"]["radiance"] = [1.0, -2.0, 1.0]
    doc["shapes"][1]["to_world"][0][0] = float("nan")
    probs = problems_of(tmp_path, doc)
    assert any(p.startswith("shapes[0].emitter.radiance: must not be negative") for p in probs)
    assert any(p.startswith("shapes[1].to_world: matrix contains NaN") for p in probs)


def test_empty_scene_and_no_emitter(tmp_path):
    doc = scene_doc()
    doc["shapes"] = []
    assert any("empty scene" in p for p in problems_of(tmp_path, doc))
    doc = scene_doc()
    del doc["shapes"][0]["emitter"]
    assert any(p.startswith("emitters: no emitter") for p in problems_of(tmp_path, doc))


def test_mesh_files_missing_escaping_unreadable(tmp_path):
    doc = scene_doc()
    (tmp_path / "bad.obj").write_text("this is not an obj file\n")
    outside = tmp_path.parent / "outside.obj"
    outside.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    doc["shapes"] += [
        {"type": "mesh", "file": "missing.ply", "material": "white"},
        {"type": "mesh", "file": "../outside.obj", "material": "white"},
        {"type": "mesh", "file": "scene.txt", "material": "white"},
    ]
    probs = problems_of(tmp_path, doc)
    assert "shapes[8].file: 'missing.ply': no such file" in probs
    assert "shapes[9].file: '../outside.obj' escapes the scene's folder" in probs
    assert any(p.startswith("shapes[10].file:") for p in probs)
    doc = scene_doc()
    doc["shapes"].append({"type": "mesh", "file": "bad.obj", "material": "white"})
    probs = problems_of(tmp_path, doc)
    assert len(probs) == 1 and probs[0].startswith("shapes[8].file:")


def test_unknown_material_reference(tmp_path):
    doc = scene_doc()
    doc["shapes"][2]["material"] = "gold"
    probs = problems_of(tmp_path, doc)
    assert probs == ["shapes[2].material: unknown material 'gold' (defined: ['green', 'red', 'white'])"]


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(ValidationError, match="cannot read scene file"):
        load_scene(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera: [unclosed\n")
    with pytest.raises(ValidationError, match="not valid YAML"):
        load_scene(bad)


def test_look_at_camera_and_inline_materials(tmp_path):
    doc = scene_doc()
    doc["camera"].pop("to_world")
    doc["camera"]["look_at"] = {"origin": [0, 0, 3.9], "target": [0, 0, 0], "up": [0, 1, 0]}
    doc["shapes"][2]["material"] = {"type": "diffuse", "reflectance": 0.25}
    sc = load_scene(write_scene(tmp_path, doc))
    ref = load_scene(EXAMPLES / "cornell-box" / "scene.yaml")
    # look_at in Mitsuba's convention reproduces the reference camera (local +x to the image left).
    np.testing.assert_allclose(sc.camera.to_world, ref.camera.to_world, atol=1e-6)
    assert np.allclose(sc.materials.albedo[sc.shape_material[2]], 0.25)


def test_inline_materials_of_shapes_with_one_name_stay_apart(tmp_path):
    doc = scene_doc()
    doc["shapes"][1]["name"] = doc["shapes"][2]["name"] = "panel"
    doc["shapes"][1]["material"] = {"type": "diffuse", "reflectance": [0.9, 0.1, 0.1]}
    doc["shapes"][2]["material"] = {"type": "diffuse", "reflectance": [0.1, 0.9, 0.1]}
    sc = load_scene(write_scene(tmp_path, doc))
    np.testing.assert_allclose(sc.materials.albedo[sc.shape_material[1]], [0.9, 0.1, 0.1])
    np.testing.assert_allclose(sc.materials.albedo[sc.shape_material[2]], [0.1, 0.9, 0.1])


def test_point_light_without_intensity(tmp_path):
    doc = scene_doc()
    doc["emitters"] = [{"type": "point", "position": [0, 0.5, 0], "intensity": [0, 0, 0]}]
    assert "emitters[0].intensity: a point light must emit in some channel" in problems_of(tmp_path, doc)
