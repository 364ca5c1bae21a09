"""Mitsuba XML import: every supported element and every warning on small snippets, and the
Cornell box written as Mitsuba XML renders the image of examples/cornell-box."""

from __future__ import annotations

import logging
import math
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from lightnet.errors import ValidationError
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import Scene, load_scene_file
from lightnet.scene.mitsuba_xml import read_mitsuba, snake

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"

SENSOR = """<sensor type="perspective"><float name="fov" value="40"/>
  <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
  <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/></film></sensor>"""
LIGHT = '<emitter type="point"><point name="position" x="0" y="0" z="3"/><rgb name="intensity" value="1"/></emitter>'


def _xml(tmp_path: Path, body: str, version: str = "3.0.0", sensor: bool = True, light: bool = True,
         name: str = "scene.xml") -> Path:
    p = tmp_path / name  # the body starts on line 7
    p.write_text(f'<?xml version="1.0"?>\n<scene version="{version}">\n{SENSOR if sensor else chr(10) * 2}\n'
                 f'{LIGHT if light else ""}\n{body}\n</scene>\n')
    return p


def _read(tmp_path, body, **kw):
    return read_mitsuba(_xml(tmp_path, body, **kw))


def _one_warning(ms, *parts):
    hits = [w for w in ms.warnings if w.startswith(parts[0]) and all(p in w for p in parts[1:])]
    assert len(hits) == 1, (parts, ms.warnings)
    return hits[0]


# --- the Cornell box -----------------------------------------------------------------------------

def _render(desc, size=48, spp=4):
    desc.camera.width = desc.camera.height = size
    sc = Scene(desc)
    net = build_network(load_manifest("direct"), sc, seed=3)
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=spp, seed=3, threads=1)).render().image
    net.close()
    return img


def test_cornell_box_xml_renders_the_example_image():
    yaml_desc = load_scene_file(ROOT / "examples" / "cornell-box" / "scene.yaml")
    xml_desc = load_scene_file(DATA / "cornell-box.xml")
    assert [s.name for s in xml_desc.shapes] == [s.name for s in yaml_desc.shapes]
    for a, b in zip(yaml_desc.shapes, xml_desc.shapes):
        np.testing.assert_allclose(b.to_world, a.to_world, atol=1e-7)  # the YAML's are float32-rounded
        assert (a.type, a.material) == (b.type, b.material)
    for k, m in yaml_desc.materials.items():
        np.testing.assert_array_equal(xml_desc.materials[k].reflectance, m.reflectance)
    np.testing.assert_allclose(xml_desc.camera.to_world, yaml_desc.camera.to_world, atol=1e-7)
    assert (xml_desc.camera.fov, xml_desc.camera.fov_axis, xml_desc.camera.width) == (39.3077, "smaller", 256)
    a, b = _render(yaml_desc), _render(xml_desc)
    assert a.mean() > 0.1
    # The same samples through geometry that differs by float32 rounding (the YAML's matrices are
    # Mitsuba's float32 values): the same image to ~1e-7.
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6)


def test_convert_writes_a_yaml_that_loads_the_same(tmp_path):
    src = tmp_path / "cornell.xml"
    src.write_text((DATA / "cornell-box.xml").read_text())
    out = tmp_path / "cornell.yaml"
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "convert", str(src), "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert text.startswith("# lightnet scene converted from cornell.xml")
    assert yaml.safe_load(text)["camera"]["fov"] == 39.3077
    a, b = load_scene_file(out), load_scene_file(src)
    for s, t in zip(a.shapes, b.shapes):
        np.testing.assert_array_equal(s.to_world, t.to_world)


def test_convert_refuses_an_output_outside_the_scene_folder(tmp_path):
    (tmp_path / "in").mkdir()
    (tmp_path / "out").mkdir()
    src = _xml(tmp_path / "in", '<shape type="obj"><string name="filename" value="m.obj"/></shape>')
    (tmp_path / "in" / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "convert", str(src), "-o", str(tmp_path / "out" / "s.yaml")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "lightnet: error:" in r.stderr and "inside the scene file's folder" in r.stderr
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "convert", str(src), "-o", str(tmp_path / "s.yaml")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load((tmp_path / "s.yaml").read_text())["shapes"][0]["file"] == "in/m.obj"


# --- transforms ----------------------------------------------------------------------------------

def _shape_matrix(tmp_path, ops: str) -> np.ndarray:
    ms = _read(tmp_path, f'<shape type="rectangle"><transform name="to_world">{ops}</transform></shape>')
    return np.array(ms.doc["shapes"][0]["to_world"])


def test_transform_operations_compose_in_order(tmp_path):
    m = _shape_matrix(tmp_path, '<scale value="2"/><rotate z="1" angle="90"/><translate x="1" y="2" z="3"/>')
    # scale, then rotate about z, then translate: (1,0,0) -> (2,0,0) -> (0,2,0) -> (1,4,3)
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1], atol=1e-12)
    m = _shape_matrix(tmp_path, '<rotate value="0, 1, 0" angle="90"/><scale x="1" y="3"/>')
    np.testing.assert_allclose(m @ [1, 1, 0, 1], [0, 3, -1, 1], atol=1e-12)
    m = _shape_matrix(tmp_path, '<matrix value="1 0 0 5  0 1 0 6  0 0 1 7  0 0 0 1"/>')
    np.testing.assert_allclose(m[:3, 3], [5, 6, 7])
    m = _shape_matrix(tmp_path, '<matrix value="0 -1 0 1 0 0 0 0 1"/>')
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [0, 1, 0, 1])
    m = _shape_matrix(tmp_path, '<translate value="1 2 3"/><lookat origin="0,0,0" target="0,0,-1" up="0,1,0"/>')
    # lookat composes like the other operations: looking along -z turns x and z round, after the translation
    np.testing.assert_allclose(m @ [0, 0, 0, 1], [-1, 2, -3, 1], atol=1e-12)


def test_toWorld_and_camelCase_names_of_mitsuba_06(tmp_path):
    assert snake("toWorld") == "to_world" and snake("intIOR") == "int_ior" and snake("fovAxis") == "fov_axis"
    ms = _read(tmp_path, '<shape type="sphere"><point name="center" x="1" y="2" z="3"/><float name="radius" value="0.5"/>'
               '<transform name="toWorld"><translate x="1"/></transform>'
               '<bsdf type="dielectric"><float name="intIOR" value="1.33"/><float name="extIOR" value="1.0"/></bsdf></shape>',
               version="0.6.0")
    s = ms.doc["shapes"][0]
    assert s["type"] == "sphere" and s["center"] == [1, 2, 3] and s["radius"] == 0.5
    assert s["to_world"][0][3] == 1
    assert ms.doc["materials"][s["material"]] == {"type": "dielectric", "ior": 1.33}


# --- values --------------------------------------------------------------------------------------

def test_colours_rgb_srgb_spectrum_and_params(tmp_path):
    ms = _read(tmp_path, """<default name="grey" value="0.25"/>
      <bsdf type="diffuse" id="a"><rgb name="reflectance" value="0.1, 0.2, 0.3"/></bsdf>
      <bsdf type="diffuse" id="b"><srgb name="reflectance" value="#ff8000"/></bsdf>
      <bsdf type="diffuse" id="c"><spectrum name="reflectance" value="$grey"/></bsdf>
      <bsdf type="diffuse" id="d"><spectrum name="reflectance" value="400:0.2, 500:0.4, 600:0.6"/></bsdf>
      <shape type="cube"><ref id="a"/></shape><shape type="cube"><ref id="b"/></shape>
      <shape type="cube"><ref id="c"/></shape><shape type="cube"><ref id="d"/></shape>""")
    m = ms.doc["materials"]
    assert m["a"]["reflectance"] == [0.1, 0.2, 0.3]
    np.testing.assert_allclose(m["b"]["reflectance"], [1.0, ((128 / 255 + 0.055) / 1.055) ** 2.4, 0.0])
    assert m["c"]["reflectance"] == [0.25] * 3
    assert m["d"]["reflectance"] == pytest.approx([0.4] * 3)
    _one_warning(ms, "a sampled <spectrum> (line 11)", "grey of its mean")


def test_unknown_param_and_bad_numbers_are_errors_with_lines(tmp_path):
    p = _xml(tmp_path, '<shape type="cube"><transform name="to_world"><translate x="1" y="oops"/></transform></shape>\n'
             '<bsdf type="diffuse" id="q"><rgb name="reflectance" value="$nothing"/></bsdf>')
    with pytest.raises(ValidationError) as exc:
        read_mitsuba(p)
    msg = str(exc.value)
    assert "line 7: <translate>: x, y, z must be numbers" in msg
    assert "line 8: $nothing has no <default" in msg


def test_include_splices_another_file(tmp_path):
    (tmp_path / "parts").mkdir()
    (tmp_path / "parts" / "walls.xml").write_text(
        '<scene version="3.0.0"><shape type="ply"><string name="filename" value="w.ply"/></shape></scene>')
    ms = _read(tmp_path, '<include filename="parts/walls.xml"/>')
    assert ms.doc["shapes"][0]["file"] == "parts/w.ply"  # relative to the including file's folder
    with pytest.raises(ValidationError, match="inside the scene's folder"):
        _read(tmp_path, '<include filename="../elsewhere.xml"/>')


# --- shapes --------------------------------------------------------------------------------------

def test_every_shape_kind(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _write_serialized(tmp_path / "m.serialized", [np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0.0]]),
                                                   np.array([[0, 0, 1], [3, 0, 1], [0, 3, 1.0]])])
    ms = _read(tmp_path, """<shape type="obj"><string name="filename" value="m.obj"/>
        <boolean name="face_normals" value="true"/></shape>
      <shape type="serialized"><string name="filename" value="m.serialized"/><integer name="shapeIndex" value="1"/></shape>
      <shape type="rectangle"/><shape type="cube"/><shape type="disk"><boolean name="flip_normals" value="true"/></shape>
      <shape type="sphere"><float name="radius" value="0.1"/></shape>""")
    kinds = [s["type"] for s in ms.doc["shapes"]]
    assert kinds == ["mesh", "mesh", "rectangle", "cube", "disk", "sphere"]
    assert ms.doc["shapes"][1]["shape_index"] == 1
    # face_normals kept per mesh: the serialized mesh without it shades smooth, as in Mitsuba (scene/normals.py)
    assert ms.doc["shapes"][0]["face_normals"] is True and ms.doc["shapes"][1]["face_normals"] is False
    assert ms.warnings == []
    desc = load_scene_file(tmp_path / "scene.xml")
    sc = Scene(desc)
    area = np.bincount(sc.tri_shape, weights=sc.tri_area, minlength=6)
    np.testing.assert_allclose(area[:5], [0.5, 4.5, 4.0, 24.0, math.pi], rtol=2e-4)
    # flip_normals on a disk turns it to face -z.
    assert np.allclose(sc.tri_normal[sc.tri_shape == 4], [0, 0, -1])


def _write_serialized(path: Path, meshes: list[np.ndarray]) -> None:
    """Mitsuba's container, version 4, single-precision, written independently of the reader."""
    blobs, offsets, pos = [], [], 0
    for v in meshes:
        body = struct.pack("<I", 0x1000) + b"mesh\0" + struct.pack("<QQ", len(v), 1)
        body += v.astype("<f4").tobytes() + np.array([0, 1, 2], dtype="<u4").tobytes()
        blob = struct.pack("<HH", 0x041C, 4) + zlib.compress(body)
        offsets.append(pos)
        pos += len(blob)
        blobs.append(blob)
    path.write_bytes(b"".join(blobs) + np.array(offsets, dtype="<u8").tobytes() + struct.pack("<I", len(meshes)))


def test_serialized_mesh_errors_are_clear(tmp_path):
    _write_serialized(tmp_path / "m.serialized", [np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0.0]])])
    _xml(tmp_path, '<shape type="serialized"><string name="filename" value="m.serialized"/>'
         '<integer name="shape_index" value="3"/></shape>')
    with pytest.raises(ValidationError, match=r"shapes\[0\]\.file: shape_index 3 out of range: the file holds 1 meshes"):
        Scene(load_scene_file(tmp_path / "scene.xml"))
    (tmp_path / "bad.serialized").write_bytes(b"\x1c\x04\x04\x00" + b"garbage" + struct.pack("<QI", 0, 1))
    _xml(tmp_path, '<shape type="serialized"><string name="filename" value="bad.serialized"/></shape>')
    with pytest.raises(ValidationError, match="corrupt zlib data"):
        Scene(load_scene_file(tmp_path / "scene.xml"))


# --- materials and emitters -----------------------------------------------------------------------

def test_bsdfs_and_their_nearest_materials(tmp_path):
    ms = _read(tmp_path, """
      <bsdf type="twosided" id="two"><bsdf type="diffuse"><rgb name="reflectance" value="0.3"/></bsdf></bsdf>
      <bsdf type="dielectric" id="glass"><string name="int_ior" value="water"/></bsdf>
      <bsdf type="thindielectric" id="thin"/>
      <bsdf type="conductor" id="gold"><string name="material" value="Au"/></bsdf>
      <bsdf type="conductor" id="etak"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.2"/></bsdf>
      <bsdf type="plastic" id="pl"><rgb name="diffuse_reflectance" value="0.6, 0.1, 0.1"/></bsdf>
      <bsdf type="roughplastic" id="rpl"><float name="alpha" value="0.1"/></bsdf>
      <bsdf type="roughconductor" id="rc"><float name="alpha" value="0.2"/></bsdf>
      <bsdf type="hair" id="weird"/>
      """ + "".join(f'<shape type="cube"><ref id="{i}"/></shape>'
                    for i in ("two", "glass", "thin", "gold", "etak", "pl", "rpl", "rc", "weird")))
    m = ms.doc["materials"]
    assert m["two"] == {"type": "diffuse", "reflectance": [0.3] * 3, "twosided": True}
    assert m["glass"]["type"] == "dielectric" and m["glass"]["ior"] == pytest.approx(1.333 / 1.000277)
    assert m["thin"]["type"] == "dielectric"
    # Issue 21: conductors, plastic and rough conductors are the BSDF library's kinds now (drawn
    # as Mitsuba defines them, one-sided as in Mitsuba), no longer approximated with a warning.
    from lightnet.scene.bsdfs import CONDUCTORS
    assert m["gold"]["type"] == "conductor"
    np.testing.assert_allclose(m["gold"]["eta"], CONDUCTORS["Au"][0])
    np.testing.assert_allclose(m["gold"]["k"], CONDUCTORS["Au"][1])
    assert m["etak"]["eta"] == pytest.approx([0.2, 0.9, 1.1]) and m["etak"]["k"] == pytest.approx([3.9, 2.4, 2.2])
    assert m["pl"]["type"] == "plastic" and m["pl"]["diffuse_reflectance"] == [0.6, 0.1, 0.1]
    assert m["pl"]["ior"] == pytest.approx(1.49 / 1.000277)
    assert m["rpl"]["type"] == "roughplastic" and m["rpl"]["alpha"] == 0.1
    assert m["rc"]["type"] == "roughconductor" and m["rc"]["alpha"] == 0.2 and m["rc"]["distribution"] == "beckmann"
    assert "weird" not in m and "material" not in ms.doc["shapes"][8]  # grey diffuse default
    _one_warning(ms, "thindielectric (line", "drawn as dielectric")
    _one_warning(ms, '<bsdf type="hair"> (line', "not supported")
    assert len(ms.warnings) == 2, ms.warnings


def test_a_twosided_conductor_is_not_warned_as_one_sided(tmp_path):
    ms = _read(tmp_path, """<bsdf type="twosided" id="m"><bsdf type="conductor"/></bsdf>
      <bsdf type="twosided" id="g"><bsdf type="dielectric"/></bsdf>
      <shape type="cube"><ref id="m"/></shape><shape type="cube"><ref id="g"/></shape>""")
    assert ms.doc["materials"]["m"]["type"] == "conductor" and ms.doc["materials"]["m"]["twosided"] is True
    assert not [w for w in ms.warnings if "one-sided" in w], ms.warnings
    scene = Scene(load_scene_file(_xml(tmp_path, '<bsdf type="conductor" id="m"/><shape type="cube"><ref id="m"/></shape>')))
    assert not scene.materials.twosided.any()  # one-sided, black from behind, as in Mitsuba (issue 21)


def test_bumpmap_wrapper_and_textures_are_named(tmp_path):
    from PIL import Image

    Image.new("RGB", (4, 4), (255, 0, 0)).save(tmp_path / "red.png")
    ms = _read(tmp_path, """
      <bsdf type="bumpmap"><texture name="map" type="bitmap"><string name="filename" value="red.png"/></texture>
        <bsdf type="diffuse" id="inner"><texture name="reflectance" type="bitmap">
          <string name="filename" value="red.png"/></texture></bsdf></bsdf>
      <texture type="checkerboard" id="chk"/>
      <bsdf type="diffuse" id="checked"><ref name="reflectance" id="chk"/></bsdf>
      <shape type="cube"><ref id="inner"/></shape><shape type="cube"><ref id="checked"/></shape>""")
    # textures on a diffuse reflectance are drawn (scene/textures.py): the YAML's texture mappings
    assert ms.doc["materials"]["inner"]["reflectance"] == {"type": "bitmap", "filename": "red.png", "raw": False,
                                                           "filter_type": "bilinear", "wrap_mode": "repeat"}
    assert ms.doc["materials"]["checked"]["reflectance"] == {"type": "checkerboard", "color0": 0.4, "color1": 0.2}
    _one_warning(ms, "bumpmap (line 8)", "the bumpmap is ignored")
    assert not any("mean colour" in w or "grey 0.5" in w for w in ms.warnings)


def test_emitters_area_point_and_skipped_kinds(tmp_path):
    from lightnet.io import write_exr
    write_exr(tmp_path / "sky.exr", np.ones((2, 4, 3)))
    ms = _read(tmp_path, """
      <shape type="rectangle"><emitter type="area"><spectrum name="radiance" value="7"/></emitter></shape>
      <emitter type="point"><transform name="to_world"><translate x="1" y="2" z="3"/></transform>
        <spectrum name="intensity" value="5"/></emitter>
      <emitter type="constant"><rgb name="radiance" value="1"/></emitter>
      <emitter type="envmap"><string name="filename" value="sky.exr"/></emitter>""", light=False)
    assert ms.doc["shapes"][0]["emitter"] == {"type": "area", "radiance": [7.0] * 3}
    # constant and envmap are read since issue 21 item 4 (tests/test_lights_21.py)
    assert ms.doc["emitters"] == [{"type": "point", "position": [1.0, 2.0, 3.0], "intensity": [5.0] * 3},
                                  {"type": "constant", "radiance": [1.0] * 3},
                                  {"type": "envmap", "filename": "sky.exr", "scale": 1.0}]
    assert not any("constant" in w or "envmap" in w for w in ms.warnings)


def test_sensor_fov_axis_focal_length_and_film(tmp_path):
    body = """<sensor type="perspective"><float name="fov" value="60"/><string name="fov_axis" value="diagonal"/>
      <film type="hdrfilm"><integer name="width" value="300"/><integer name="height" value="400"/></film></sensor>"""
    cam = _read(tmp_path, body, sensor=False).doc["camera"]
    assert (cam["width"], cam["height"], cam["fov_axis"]) == (300, 400, "x")
    assert math.tan(math.radians(cam["fov"]) / 2) == pytest.approx(math.tan(math.radians(30)) * 300 / 500)
    cam = _read(tmp_path, '<sensor type="perspective"><string name="focal_length" value="50mm"/></sensor>',
                sensor=False).doc["camera"]
    assert (cam["width"], cam["height"], cam["fov_axis"]) == (768, 576, "x")
    # Mitsuba's parse_fov: a focal length gives the fov across the 36 x 24 mm film's diagonal; the
    # horizontal half-angle's tangent is then the diagonal one's times width / diagonal of the film.
    diag_fov = 2 * math.atan(math.hypot(36, 24) / (2 * 50))
    want_x = 2 * math.atan(math.tan(diag_fov / 2) * 768 / math.hypot(768, 576))
    assert cam["fov"] == pytest.approx(math.degrees(want_x), rel=1e-12)
    assert cam["fov"] == pytest.approx(38.18, abs=0.01)  # not the 39.60 of 36 mm across x
    cam = _read(tmp_path, '<sensor type="perspective"><string name="focal_length" value="35mm"/>'
                '<string name="fov_axis" value="y"/><film type="hdrfilm"><integer name="width" value="400"/>'
                '<integer name="height" value="400"/></film></sensor>', sensor=False).doc["camera"]
    # A square film: the horizontal fov's tangent is the diagonal one's over sqrt(2); fov_axis is overridden.
    assert math.tan(math.radians(cam["fov"]) / 2) == pytest.approx(math.hypot(36, 24) / 70 / math.sqrt(2), rel=1e-12)
    ms = _read(tmp_path, '<sensor type="thinlens"><float name="fov" value="30"/><float name="aperture_radius" value="0.1"/>'
               '<float name="near_clip" value="0.1"/><float name="weird_knob" value="2"/></sensor>', sensor=False)
    _one_warning(ms, "thinlens sensor", "no depth of field")
    _one_warning(ms, "sensor type=\"thinlens\" property 'weird_knob' (line 7)", "ignored")
    assert read_mitsuba(_xml(tmp_path, "", sensor=True)).doc["camera"]["fov_axis"] == "x"  # Mitsuba's default


def test_unsupported_elements_are_said_once_with_lines(tmp_path):
    ms = _read(tmp_path, """<integrator type="path"/>
      <shape type="cylinder"/>
      <shape type="cylinder"/>
      <medium type="homogeneous"/>
      <shape type="cube"><transform name="to_world"><skew value="1"/></transform><wibble/></shape>""")
    _one_warning(ms, '<integrator type="path"> (line 7)', "network manifest")
    _one_warning(ms, '<shape type="cylinder"> (line 8 and 1 more)', "skipped")  # shapegroups: drawn (instances)
    _one_warning(ms, '<medium type="homogeneous"> (line 10)', "skipped")
    _one_warning(ms, "<skew> in a <transform> (line 11)")
    _one_warning(ms, "<wibble> (line 11)", "not a Mitsuba property")
    assert len(ms.warnings) == 5


def test_warnings_are_logged_once_when_a_scene_loads(tmp_path, caplog):
    # ward: still approximated (issue 21's plastic and roughplastic are drawn now, without a warning)
    p = _xml(tmp_path, '<bsdf type="ward" id="p"/><shape type="cube"><ref id="p"/></shape>'
             '<shape type="cube"><bsdf type="ward"/></shape>')
    with caplog.at_level(logging.WARNING, logger="lightnet.scene"):
        load_scene_file(p)
    said = [r.getMessage() for r in caplog.records]
    assert said == ["lightnet: warning: ward (line 7 and 1 more) drawn as diffuse with its "
                    "diffuse_reflectance: the glossy part is dropped"]


# --- hostile XML ---------------------------------------------------------------------------------

@pytest.mark.parametrize("text, message", [
    ('<?xml version="1.0"?><!DOCTYPE scene [<!ENTITY a "aaaa">]><scene version="3.0.0">&a;</scene>',
     "DOCTYPE declarations are not accepted"),
    ('<?xml version="1.0"?><!DOCTYPE scene SYSTEM "file:///etc/passwd"><scene/>', "DOCTYPE declarations are not accepted"),
    ('<scene version="3.0.0"><shape type="cube">', "not well-formed XML"),
    ("<scene>" + "<a>" * 100 + "</a>" * 100 + "</scene>", "nested more than 64 levels"),
    ('<scenery/>', "the root element must be <scene>"),
    ('<scene version="3.0.0"><shape type="cube"/></scene>', "no <sensor>"),
    ('<scene version="3.0.0"><shape type="cube"><ref id="nope"/></shape></scene>', 'ref id="nope"'),
])
def test_hostile_or_broken_xml_is_one_clear_error(tmp_path, text, message):
    p = tmp_path / "s.xml"
    p.write_text(text)
    with pytest.raises(ValidationError) as exc:
        read_mitsuba(p)
    assert message in str(exc.value)


def test_an_xml_above_the_document_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("LIGHTNET_MAX_DOCUMENT_BYTES", "1K")
    p = _xml(tmp_path, "<!-- " + "x" * 2000 + " -->")
    with pytest.raises(ValidationError, match="LIGHTNET_MAX_DOCUMENT_BYTES"):
        read_mitsuba(p)


def test_render_command_takes_xml(tmp_path):
    src = tmp_path / "cornell.xml"
    src.write_text((DATA / "cornell-box.xml").read_text().replace('value="256"', 'value="16"'))
    out = tmp_path / "c.png"
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(src), "-o", str(out), "--spp", "1",
                        "--threads", "1", "-q"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 0 and "16x16 1 spp" in r.stdout


def test_every_file_the_scene_reads_is_listed(tmp_path):
    """What the scene store must carry: a texture or MTL left behind would draw grey, not fail."""
    from PIL import Image

    from lightnet.scene.dependencies import scene_files_used

    (tmp_path / "tex").mkdir()
    Image.new("RGB", (2, 2), (10, 200, 30)).save(tmp_path / "tex" / "g.png")
    (tmp_path / "m.mtl").write_text("newmtl a\nKd 0.2 0.2 0.2\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n")
    (tmp_path / "more.xml").write_text('<scene version="3.0.0"><shape type="obj"><string name="filename" value="m.obj"/>'
                                       '</shape></scene>')
    p = _xml(tmp_path, '<include filename="more.xml"/><bsdf type="diffuse" id="t"><texture name="reflectance" '
             'type="bitmap"><string name="filename" value="tex/g.png"/></texture></bsdf>'
             '<shape type="cube"><ref id="t"/></shape>')
    names = sorted(f.relative_to(tmp_path).as_posix() for f in scene_files_used(load_scene_file(p)))
    assert names == ["m.mtl", "m.obj", "more.xml", "tex/g.png"]


def test_the_compiled_scene_keeps_the_translation_warnings(tmp_path):
    p = _xml(tmp_path, '<shape type="cube"><bsdf type="ward"/></shape>')
    sc = Scene(load_scene_file(p))
    assert len(sc.warnings) == 1 and sc.warnings[0].startswith("ward (line 7)")


def test_a_raw_bitmap_is_not_srgb_decoded(tmp_path):
    from PIL import Image

    Image.new("RGB", (4, 4), (128, 64, 255)).save(tmp_path / "n.png")
    tex = '<texture name="reflectance" type="bitmap"><string name="filename" value="n.png"/>{}</texture>'
    ms = _read(tmp_path, f"""<bsdf type="diffuse" id="raw">{tex.format('<boolean name="raw" value="true"/>')}</bsdf>
      <bsdf type="diffuse" id="srgb">{tex.format('')}</bsdf>
      <shape type="rectangle"><ref id="raw"/></shape><shape type="rectangle"><ref id="srgb"/></shape>""")
    m = ms.doc["materials"]
    assert m["raw"]["reflectance"]["raw"] is True and m["srgb"]["reflectance"]["raw"] is False
    from lightnet.scene.scene import load_scene   # the mean colour ops that do not draw textures use
    sc = load_scene(tmp_path / "scene.xml")
    alb = {n: sc.materials.albedo[i] for i, n in enumerate(sc.materials.names)}
    np.testing.assert_allclose(alb["raw"], [128 / 255, 64 / 255, 1.0], rtol=1e-6)
    np.testing.assert_allclose(alb["srgb"], [((x / 255 + 0.055) / 1.055) ** 2.4 for x in (128, 64, 255)], rtol=1e-6)


def test_a_missing_texture_is_an_error_not_grey(tmp_path):
    p = _xml(tmp_path, '<bsdf type="diffuse" id="t"><texture name="reflectance" type="bitmap">'
             '<string name="filename" value="nowhere.jpg"/></texture></bsdf><shape type="cube"><ref id="t"/></shape>')
    with pytest.raises(ValidationError, match=r"line 7: bitmap texture 'nowhere.jpg': missing, unreadable"):
        read_mitsuba(p)
