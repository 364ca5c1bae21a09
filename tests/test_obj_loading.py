"""OBJ files load with the right geometry: positions and areas, not only triangle counts."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import yaml

from lightnet.errors import ValidationError
from lightnet.scene import load_scene
from lightnet.scene.obj_loader import parse_obj


def _areas(tris: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)


def _obj(text: str):
    return parse_obj(text.encode())


# Two unit squares, the second written with negative indices after more vertices were read: resolved
# against the final count (trimesh's bug) the second square would reuse the first's corners.
NEGATIVE = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
f -4 -3 -2 -1
v 0 0 5
v 2 0 5
v 2 2 5
v 0 2 5
f -4 -3 -2
f -4 -2 -1
"""


def test_negative_indices_count_back_from_the_vertices_read_so_far():
    m = _obj(NEGATIVE)
    tris = m.triangles()
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    np.testing.assert_allclose(tris[2], [[0, 0, 5], [2, 0, 5], [2, 2, 5]])
    np.testing.assert_allclose(_areas(tris), [0.5, 0.5, 2.0, 2.0])
    assert _areas(tris)[2:].sum() == pytest.approx(4.0)  # the second square is 2 x 2 at z = 5


def test_ngon_is_fan_triangulated_with_its_area():
    # A regular hexagon of circumradius 1 (area 3*sqrt(3)/2) and a quad, with v/vt/vn parts.
    ang = np.arange(6) * np.pi / 3
    lines = [f"v {np.cos(a):.17g} {np.sin(a):.17g} 0" for a in ang]
    lines += ["v 3 0 0", "v 4 0 0", "v 4 2 0", "v 3 2 0", "vt 0 0", "vt 1 0", "vn 0 0 1"]
    lines += ["f 1/1/1 2/2/1 3/1/1 4//1 5/2 6", "f 7//1 8//1 9//1 10//1"]
    m = _obj("\n".join(lines) + "\n")
    tris = m.triangles()
    assert len(tris) == 4 + 2
    assert _areas(tris[:4]).sum() == pytest.approx(3 * np.sqrt(3) / 2, rel=1e-12)
    assert _areas(tris[4:]).sum() == pytest.approx(2.0)
    # Fan from the first corner: every hexagon triangle has vertex 0 at (1, 0, 0).
    np.testing.assert_allclose(tris[:4, 0], np.tile([1.0, 0, 0], (4, 1)), atol=1e-15)
    np.testing.assert_allclose(tris[3, 2], [np.cos(ang[5]), np.sin(ang[5]), 0])
    # Missing parts are -1, given ones resolved.
    np.testing.assert_array_equal(m.uv_index[:4], [[0, 1, 0], [0, 0, -1], [0, -1, 1], [0, 1, -1]])
    np.testing.assert_array_equal(m.normal_index[4:], [[0, 0, 0], [0, 0, 0]])
    assert (m.normal_index[3] == [0, -1, -1]).all()


def test_objects_groups_and_usemtl_keep_each_face_in_place():
    text = """\
mtllib scene.mtl
o floor
v -1 0 -1
v 1 0 -1
v 1 0 1
v -1 0 1
usemtl white
f 1 4 3 2
g wall
v -1 0 -1
v -1 2 -1
v 1 2 -1
v 1 0 -1
usemtl red
f -4 -3 -2 -1
o light
v -0.25 1.9 -0.25
v 0.25 1.9 -0.25
v 0.25 1.9 0.25
usemtl lamp
f -3 -1 -2
"""
    m = _obj(text)
    tris = m.triangles()
    assert m.groups == ["floor", "wall", "light"]
    assert m.material_names == ["white", "red", "lamp"]
    np.testing.assert_array_equal(m.face_material, [0, 0, 1, 1, 2])
    np.testing.assert_allclose(_areas(tris), [2, 2, 2, 2, 0.125])
    np.testing.assert_allclose(tris[2:4].reshape(-1, 3)[:, 2], -1)  # the wall lies in z = -1
    np.testing.assert_allclose(tris[4], [[-0.25, 1.9, -0.25], [0.25, 1.9, 0.25], [0.25, 1.9, -0.25]])


@pytest.mark.parametrize("text, message", [
    ("v 0 0 0\nv 1 0 0\nf 1 2 -3\n", "line 3: vertex index -3 is out of range (2 read before"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", "line 4: vertex index 0 is out of range"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "line 4: a face needs at least 3 vertices"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "line 4: a face reference must be"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3-\n", "line 4: a face reference must be"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2 3\n", "line 4: texture coordinate index 1 is out of range"),
    ("v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "line 1: 'v' needs 3 numbers"),
    ("v 0 0 0\n", "no faces"),
])
def test_malformed_obj_names_the_line(text, message):
    with pytest.raises(ValueError, match=None) as exc:
        _obj(text)
    assert message in str(exc.value)


def _scene_with(tmp_path, obj_text: str, mtl_text: str | None, shape_extra: dict | None = None):
    (tmp_path / "m.obj").write_text(obj_text)
    if mtl_text is not None:
        (tmp_path / "scene.mtl").write_text(mtl_text)
    shape = {"type": "mesh", "file": "m.obj", "name": "room", **(shape_extra or {})}
    doc = {"camera": {"look_at": {"origin": [0, 1, 4], "target": [0, 1, 0]}, "fov": 40, "width": 8, "height": 8},
           "materials": {}, "shapes": [shape],
           "emitters": [{"type": "point", "position": [0, 1.5, 0], "intensity": 1}]}
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "scene.yaml"


MTL = """\
newmtl white
Kd 0.8 0.8 0.8
newmtl red
Kd 0.6 0.1 0.1
illum 2
newmtl lamp
Kd 0 0 0
Ke 4 4 3
newmtl chrome
illum 3
newmtl glass
Ni 1.33
illum 7
newmtl odd
Kd 0.3 0.3 0.3
illum 9
"""


def test_mtl_materials_become_shapes_with_their_materials(tmp_path, caplog):
    obj = "mtllib scene.mtl\n" + "".join(
        f"v {x} 0 {z}\nv {x + 1} 0 {z}\nv {x + 1} 1 {z}\nusemtl {name}\nf -3 -2 -1\n"
        for x, z, name in [(0, 0, "white"), (2, 0, "red"), (4, 0, "lamp"), (6, 0, "chrome"),
                           (8, 0, "glass"), (10, 0, "odd"), (12, 0, "white")])
    path = _scene_with(tmp_path, obj, MTL)
    with caplog.at_level(logging.WARNING, logger="lightnet.scene"):
        sc = load_scene(path)
    by = {n: i for i, n in enumerate(sc.shape_names)}
    assert set(by) == {f"room/{n}" for n in ("white", "red", "lamp", "chrome", "glass", "odd")}
    mats = sc.materials
    kind = {n: int(mats.kind[sc.shape_material[i]]) for n, i in by.items()}
    assert kind == {"room/white": 0, "room/red": 0, "room/lamp": 0, "room/chrome": 1, "room/glass": 2, "room/odd": 0}
    np.testing.assert_allclose(mats.albedo[sc.shape_material[by["room/red"]]], [0.6, 0.1, 0.1])
    assert mats.ior[sc.shape_material[by["room/glass"]]] == pytest.approx(1.33)
    np.testing.assert_allclose(sc.shape_radiance[by["room/lamp"]], [4, 4, 3])
    assert not sc.shape_emissive[by["room/white"]]
    # Both white triangles (x = 0 and x = 12) went to the one white shape, in place.
    white = sc.triangles[sc.tri_shape == by["room/white"]]
    np.testing.assert_allclose(sorted(white[:, 0, 0]), [0, 12])
    assert sc.area_lights.count == 1 and sc.area_lights.area[0] == pytest.approx(0.5)
    # The one approximation is said once, naming the material and what was done.
    said = [r.getMessage() for r in caplog.records if "approximated" in r.getMessage()]
    assert len(said) == 1 and "'odd' (illum 9 drawn as diffuse)" in said[0]
    assert said == [f"lightnet: warning: {w}" for w in sc.warnings if "approximated" in w]


def test_a_material_in_the_scene_overrides_the_obj_materials(tmp_path):
    obj = "mtllib scene.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nusemtl red\nf 1 2 3\nusemtl white\nf 1 3 2\n"
    path = _scene_with(tmp_path, obj, MTL, {"material": {"type": "diffuse", "reflectance": 0.25}})
    sc = load_scene(path)
    assert sc.shape_names == ["room"]
    np.testing.assert_allclose(sc.materials.albedo[sc.shape_material[0]], 0.25)


def test_a_negative_index_obj_in_a_scene_gets_its_area(tmp_path):
    sc = load_scene(_scene_with(tmp_path, NEGATIVE, None))
    assert sc.tri_area.sum() == pytest.approx(1.0 + 4.0)
    np.testing.assert_allclose(sc.bbox, [[0, 0, 0], [2, 2, 5]])


def test_a_bad_face_line_is_a_scene_error_naming_the_shape(tmp_path):
    with pytest.raises(ValidationError, match=r"shapes\[0\]\.file: line 4: vertex index 7 is out of range"):
        load_scene(_scene_with(tmp_path, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", None))


@pytest.mark.parametrize("refs, uv, normal", [
    ("-3/1/2 -2/2/1 -1/3/2", [0, 1, 2], [1, 0, 1]),   # every reference a/b/c (the fast reader)
    ("1//2 2//1 3//2", [-1, -1, -1], [1, 0, 1]),      # every reference a//c
    ("1/3 2/2 3/1", [2, 1, 0], [-1, -1, -1]),         # every reference a/b
    ("1/3 2//2 3/1/1", [2, -1, 0], [-1, 1, 0]),       # mixed forms (the general reader)
])
def test_each_reference_form_resolves_the_same(refs, uv, normal):
    m = _obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nvn 0 0 -1\nf " + refs + "\n")
    np.testing.assert_array_equal(m.faces, [[0, 1, 2]])
    np.testing.assert_array_equal(m.uv_index, [uv])
    np.testing.assert_array_equal(m.normal_index, [normal])


def test_lines_of_other_kinds_are_named_once():
    m = _obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nvp 0.5\nf 1 2 3\nl 2 3\ncurv 0 1 1 2\n")
    assert len(m.faces) == 1
    assert m.warnings == ["ignored 4 OBJ lines of kind curv, l, vp (first at line 4)"]


def test_ply_quads_and_ngons_keep_their_area(tmp_path):
    from lightnet.scene.meshes import load_mesh

    (tmp_path / "q.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 9\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n2 0 0\n2 2 0\n0 2 0\n0 0 1\n1 0 1\n1.5 1 1\n0.5 2 1\n-0.5 1 1\n4 0 1 2 3\n5 4 5 6 7 8\n")
    tris = load_mesh(tmp_path / "q.ply").triangles
    a = _areas(tris)
    assert len(tris) == 2 + 3
    assert a[:2].sum() == pytest.approx(4.0) and a[2:].sum() == pytest.approx(2.5)  # shoelace of the pentagon
    np.testing.assert_allclose(tris[2:].reshape(-1, 3)[:, 2], 1.0)


@pytest.mark.parametrize("vertices, face, message", [
    ("0 0 0\n1 0 0\n0 1 0\n", "3 0 1 7", r"face vertex indices must be in \[0, 3\), got min 0 max 7"),
    ("0 0 0\n1e300 0 0\n0 1 0\n", "3 0 1 2", r"vertex coordinate of magnitude above 1e\+12"),
])
def test_a_corrupt_ply_is_an_error_not_a_traceback(tmp_path, vertices, face, message):
    from lightnet.scene.meshes import load_mesh

    (tmp_path / "bad.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face 1\nproperty list uchar int vertex_indices\nend_header\n{vertices}{face}\n")
    with pytest.raises(ValueError, match=message):
        load_mesh(tmp_path / "bad.ply")


# Three a/b/c references and three plain ones: as many slashes as an all-a/b file has. Read as
# a/b, the face lists pair the wrong numbers ([[0, 0, 1], [2, 2, 4]]) and no error says so.
MIXED_FORMS = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 3\nv 2 0 3\nv 0 2 3\n"
               + "vt 0 0\nvt 1 0\nvt 0 1\nvt 0 0\nvt 1 0\nvt 0 1\n"
               + "vn 0 0 1\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\n"
               + "f 1/1/1 2/2/2 3/3/3\nf 4 5 6\n")


def test_a_file_mixing_reference_forms_line_by_line_keeps_its_geometry():
    m = _obj(MIXED_FORMS)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [3, 4, 5]])
    tris = m.triangles()
    np.testing.assert_allclose(tris[1], [[0, 0, 3], [2, 0, 3], [0, 2, 3]])
    np.testing.assert_allclose(_areas(tris), [0.5, 2.0])
    np.testing.assert_array_equal(m.uv_index, [[0, 1, 2], [-1, -1, -1]])
    np.testing.assert_array_equal(m.normal_index, [[0, 1, 2], [-1, -1, -1]])


@pytest.mark.parametrize("refs", ["1/1 2/2 3/3\nf 4//1 5//2 6//3", "1/1/1 2//2 3/3/3\nf 4/1/1 5//2 6/3/3"])
def test_reference_forms_that_vary_per_reference_are_read_by_the_general_parser(refs):
    m = _obj(MIXED_FORMS.rsplit("f ", 2)[0] + "f " + refs + "\n")
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_allclose(_areas(m.triangles()), [0.5, 2.0])


@pytest.mark.parametrize("text, message", [
    # The total count of numbers is 3 x lines, so the fast reader used to shift numbers along.
    ("v 0 0 0 1\nv 1 0\nv 0 1 0\nf 1 2 3\n", "line 2: 'v' needs 3 numbers"),
    ("v 0 0 0 1 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "line 1: 'v' needs 3 numbers (4 with w, 6 with a colour)"),
    ("v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n", "line 2: 'v' needs 3 numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1 0\nvn 0 0\nf 1 2 3\n", "line 4: 'vn' needs 3 numbers"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0 0 0\nvt 1\nf 1 2 3\n", "line 4: 'vt' needs 1 to 3 numbers"),
])
def test_a_vertex_line_with_the_wrong_count_is_an_error_naming_it(text, message):
    with pytest.raises(ValueError) as exc:
        _obj(text)
    assert message in str(exc.value)


def test_vertex_lines_of_varying_allowed_widths_keep_their_numbers():
    # vt with 3, 1 and 2 numbers (the sum is 2 x lines): each line's u, v stay its own.
    m = _obj("v 0 0 0 1\nv 1 0 0 0.5 0.5 0.5\nv 0 1 0\nvt 0.1 0.2 0.3\nvt 0.4\nvt 0.5 0.6\nf 1/1 2/2 3/3\n")
    np.testing.assert_allclose(m.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(m.uvs, [[0.1, 0.2], [0.4, 0.0], [0.5, 0.6]])
    m = _obj("v 0 0 0 1\nv 1 0 0 1\nv 0 1 0 1\nvt 0.5\nvt 0.25\nf 1/1 2/2 3/1\n")  # every line alike
    np.testing.assert_allclose(m.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(m.uvs, [[0.5, 0.0], [0.25, 0.0]])


TRANSPARENT_MTL = """\
newmtl pane
Kd 0.9 0.9 0.9
Ni 1.45
d 0.1
illum 2
newmtl veil
Kd 0.5 0.5 0.5
Tr 0.7
newmtl sheet
Kd 0.4 0.4 0.4
Ni 1.3
d 1.0
Tr 0.5
newmtl plain
Kd 0.3 0.3 0.3
Ni 1.5
d 1
"""


def test_mtl_transparency_becomes_glass_with_ni_or_is_said_ignored(tmp_path):
    from lightnet.scene.obj_loader import read_mtl

    (tmp_path / "t.mtl").write_text(TRANSPARENT_MTL)
    ms = read_mtl(tmp_path / "t.mtl")
    assert ms["pane"].kind == "dielectric" and ms["pane"].ior == pytest.approx(1.45)
    assert "d 0.1 with Ni drawn as clear glass of IOR 1.45" in ms["pane"].approximated
    assert ms["veil"].kind == "diffuse" and "Tr 0.7 transparency ignored (no Ni" in ms["veil"].approximated
    # d wins over Tr (exporters that write Tr inverted): d 1 is opaque.
    assert ms["sheet"].kind == "diffuse" and ms["sheet"].approximated is None
    assert ms["plain"].kind == "diffuse" and ms["plain"].approximated is None


def test_transparent_mtl_in_a_scene_is_glass_and_said_once(tmp_path, caplog):
    obj = "mtllib scene.mtl\n" + "".join(
        f"v {x} 0 0\nv {x + 1} 0 0\nv {x + 1} 1 0\nusemtl {name}\nf -3 -2 -1\n"
        for x, name in [(0, "pane"), (2, "veil"), (4, "plain")])
    path = _scene_with(tmp_path, obj, TRANSPARENT_MTL)
    with caplog.at_level(logging.WARNING, logger="lightnet.scene"):
        sc = load_scene(path)
    by = {n: i for i, n in enumerate(sc.shape_names)}
    kind = {n: int(sc.materials.kind[sc.shape_material[i]]) for n, i in by.items()}
    assert kind == {"room/pane": 2, "room/veil": 0, "room/plain": 0}
    said = [r.getMessage() for r in caplog.records if "approximated" in r.getMessage()]
    assert len(said) == 1 and "'pane' (d 0.1 with Ni" in said[0] and "'veil' (Tr 0.7" in said[0]
