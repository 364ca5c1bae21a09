"""Textured scenes end to end: read from the scene YAML, Mitsuba XML and OBJ/MTL, drawn by
pathtrace and direct at every vertex, compared with Mitsuba 3 (scalar_rgb) at equal spp; untextured
ops keep the mean colour and say so once. The cluster test is tests/distribution/test_textured_cluster.py."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import lightnet
from lightnet.errors import ValidationError
from lightnet.scene.dependencies import scene_files
from lightnet.scene.scene import load_scene

EYE = "[[1,0,0,{x}],[0,1,0,{y}],[0,0,1,0],[0,0,0,1]]"
YAML = """\
camera: {{look_at: {{origin: [0, 0, 4], target: [0, 0, 0], up: [0, 1, 0]}}, fov: 45, width: {w}, height: {w}}}
materials:
  tex: {{type: diffuse, reflectance: {{type: bitmap, filename: tex.png}}}}
  chk: {{type: diffuse, reflectance: {{type: checkerboard, color0: [0.8, 0.2, 0.1], color1: [0.1, 0.3, 0.9],
         to_uv: [[4,0,0,0],[0,4,0,0],[0,0,1,0],[0,0,0,1]]}}}}
shapes:
  - {{type: rectangle, material: tex, to_world: [[1,0,0,-1],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}
  - {{type: rectangle, material: chk, to_world: [[1,0,0,1],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}
  - {{type: rectangle, to_world: [[0.2,0,0,0],[0,-0.2,0,0],[0,0,-1,2],[0,0,0,1]], emitter: {{radiance: [30, 30, 30]}}}}
"""
XML = """\
<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="45"/>
    <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{w}"/>
      <rfilter type="box"/></film>
    <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
  </sensor>
  <bsdf type="diffuse" id="tex"><texture type="bitmap" name="reflectance">
    <string name="filename" value="tex.png"/></texture></bsdf>
  <bsdf type="diffuse" id="chk"><texture type="checkerboard" name="reflectance">
    <rgb name="color0" value="0.8, 0.2, 0.1"/><rgb name="color1" value="0.1, 0.3, 0.9"/>
    <transform name="to_uv"><scale x="4" y="4"/></transform></texture></bsdf>
  <shape type="rectangle"><transform name="to_world"><translate x="-1"/></transform><ref id="tex"/></shape>
  <shape type="rectangle"><transform name="to_world"><translate x="1"/></transform><ref id="chk"/></shape>
  <shape type="rectangle"><transform name="to_world"><matrix value="0.2 0 0 0  0 -0.2 0 0  0 0 -1 2  0 0 0 1"/>
    </transform><emitter type="area"><rgb name="radiance" value="30, 30, 30"/></emitter></shape>
</scene>
"""


def textured_scene(folder: Path, width: int = 32, spp: int = 16) -> tuple[Path, Path]:
    """The scene of this module as YAML and as Mitsuba XML, with its 8 x 8 PNG beside them."""
    img = (np.random.default_rng(2).random((8, 8, 3)) * 255).astype(np.uint8)
    Image.fromarray(img).save(folder / "tex.png")
    (folder / "scene.yaml").write_text(YAML.format(w=width))
    (folder / "scene.xml").write_text(XML.format(w=width, spp=spp))
    return folder / "scene.yaml", folder / "scene.xml"


_MITSUBA = r"""
import sys
import numpy as np
import mitsuba as mi
mi.set_variant("scalar_rgb")
scene = mi.load_file(sys.argv[1])
img = np.array(mi.render(scene, spp=int(sys.argv[2]), seed=int(sys.argv[3]),
                        integrator=mi.load_dict({"type": "path", "max_depth": -1})))
np.save(sys.argv[4], img[..., :3].astype(np.float64))
"""


def mitsuba_image(xml: Path, spp: int, seed: int, out: Path) -> np.ndarray:
    res = subprocess.run([sys.executable, "-c", _MITSUBA, str(xml), str(spp), str(seed), str(out)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return np.load(out)


def test_pathtrace_draws_textures_as_mitsuba(tmp_path):
    pytest.importorskip("mitsuba")
    yml, xml = textured_scene(tmp_path)
    spp = 256
    ref = mitsuba_image(xml, spp, 0, tmp_path / "mi.npy")
    img = lightnet.render(str(yml), network="pathtrace", spp=spp)
    m_ref, m_img = ref.mean(axis=(0, 1)), img.mean(axis=(0, 1))
    assert np.all(np.abs(m_img / m_ref - 1) < 0.01), (m_img, m_ref)
    # the pattern itself: per-pixel correlation with Mitsuba's picture, each channel
    for c in range(3):
        assert np.corrcoef(img[..., c].ravel(), ref[..., c].ravel())[0, 1] > 0.99
    # the noise: lightnet's distance from Mitsuba at most 1.1x that of two Mitsuba renders (seeds 0, 1)
    ref1 = mitsuba_image(xml, spp, 1, tmp_path / "mi1.npy")
    assert np.sqrt(((img - ref) ** 2).mean()) <= 1.1 * np.sqrt(((ref1 - ref) ** 2).mean())
    # and a mean-colour drawing would not pass: the checker's red and blue cells are told apart
    right = img[8:24, 17:30]
    assert right[..., 0].max() > 2.5 * right[..., 0].min()


def test_direct_draws_the_texture_at_the_request(tmp_path):
    yml, _ = textured_scene(tmp_path)
    sc = load_scene(yml)
    a = lightnet.render(str(yml), network="direct", spp=64)
    # the checkerboard's two colours show in the direct image: red where color0, blue where color1
    right = a[8:24, 17:30]
    red = right[..., 0] > right[..., 2]
    assert 0.3 < red.mean() < 0.7
    assert sc.has_textures and sc.materials.texture.tolist().count(-1) == 1


def test_xml_and_yaml_are_the_same_scene_and_ship_the_texture(tmp_path):
    yml, xml = textured_scene(tmp_path, width=16)
    a = lightnet.render(str(yml), network="pathtrace", spp=4)
    b = lightnet.render(str(xml), network="pathtrace", spp=4)
    assert np.array_equal(a, b) and a.mean() > 0
    assert set(scene_files(yml)) == {"scene.yaml", "tex.png"}
    assert set(scene_files(xml)) == {"scene.xml", "tex.png"}


def test_obj_uvs_and_mtl_map_kd(tmp_path):
    yml, _ = textured_scene(tmp_path, width=16)
    # the left quad as an OBJ whose vt run downwards, and its MTL's map_Kd: Mitsuba's OBJ reader flips v
    # (measured: at y = 0.9 of [-1, 1]^2 its rectangle has v = 0.95, an OBJ quad with vt = (x+1)/2, (y+1)/2
    # v = 0.05), so this OBJ draws as the rectangle does
    (tmp_path / "quad.obj").write_text("mtllib quad.mtl\nv -2 -1 0\nv 0 -1 0\nv 0 1 0\nv -2 1 0\n"
                                       "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nusemtl t\nf 1/1 2/2 3/3 4/4\n")
    (tmp_path / "quad.mtl").write_text("newmtl t\nKd 0.5 0.5 0.5\nmap_Kd tex.png\n")
    doc = yml.read_text().replace("  - {type: rectangle, material: tex, to_world: [[1,0,0,-1],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}",
                                  "  - {type: mesh, file: quad.obj}")
    (tmp_path / "obj.yaml").write_text(doc)
    want = lightnet.render(str(yml), network="direct", spp=4)
    got = lightnet.render(str(tmp_path / "obj.yaml"), network="direct", spp=4)
    assert np.abs(got - want).max() < 1e-4 * max(want.max(), 1)
    assert set(scene_files(tmp_path / "obj.yaml")) == {"obj.yaml", "quad.obj", "quad.mtl", "tex.png"}


def test_photon_gi_draws_the_texture_at_the_request_and_warns_once(tmp_path, caplog):
    yml, _ = textured_scene(tmp_path, width=16)
    with caplog.at_level(logging.WARNING, logger="lightnet.lighting"):
        img = lightnet.render(str(yml), network="photon-gi", spp=4)
    said = [r.getMessage() for r in caplog.records if "textured materials" in r.getMessage()]
    assert len(said) == 1 and "'tex'" in said[0] and "'chk'" in said[0] and "mean colour" in said[0]
    right = img[4:12, 9:15]          # the checkerboard drawn, not its mean: red and blue cells
    assert (right[..., 0] > right[..., 2]).any() and (right[..., 2] > right[..., 0]).any()
    # the mean colour those photons carry: the texture's linear mean
    sc = load_scene(yml)
    srgb = np.asarray(Image.open(tmp_path / "tex.png"), dtype=np.float64) / 255.0
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4).reshape(-1, 3).mean(axis=0)
    assert np.allclose(sc.materials.albedo[sc.materials.names.index("tex")], lin, atol=1e-6)


def test_a_shape_without_uvs_draws_the_mean_and_says_so_and_a_missing_image_is_an_error(tmp_path, caplog):
    yml, _ = textured_scene(tmp_path, width=8)
    doc = yml.read_text().replace("- {type: rectangle, material: chk,", "- {type: cube, material: chk,")
    (tmp_path / "cube.yaml").write_text(doc)
    with caplog.at_level(logging.WARNING, logger="lightnet.scene"):
        sc = load_scene(tmp_path / "cube.yaml")
    said = [r.getMessage() for r in caplog.records if "mean colour" in r.getMessage()]
    assert len(said) == 1 and "'cube1' ('chk')" in said[0] and "without texture coordinates" in said[0]
    m = sc.materials.names.index("chk (texture mean)")
    assert sc.materials.texture[m] == -1 and np.allclose(sc.materials.albedo[m], [0.45, 0.25, 0.5])
    assert sc.materials.texture[sc.materials.names.index("tex")] >= 0   # the rectangle still draws its texture
    doc = yml.read_text().replace("tex.png", "nothere.png")
    (tmp_path / "missing.yaml").write_text(doc)
    with pytest.raises(ValidationError, match=r"materials\.tex\.reflectance\.filename: 'nothere.png': no such file"):
        load_scene(tmp_path / "missing.yaml")


def test_a_textured_roughplastic_matches_mitsuba(tmp_path):
    """plastic's kd textured: pathtrace puts the texel into the parameter row at each vertex."""
    pytest.importorskip("mitsuba")
    _, xml = textured_scene(tmp_path)
    text = xml.read_text().replace(
        '<bsdf type="diffuse" id="tex"><texture type="bitmap" name="reflectance">',
        '<bsdf type="roughplastic" id="tex"><string name="distribution" value="ggx"/>'
        '<float name="alpha" value="0.2"/><texture type="bitmap" name="diffuse_reflectance">')
    assert "roughplastic" in text
    xml.write_text(text)
    spp = 256
    ref = mitsuba_image(xml, spp, 0, tmp_path / "mi.npy")
    ref1 = mitsuba_image(xml, spp, 1, tmp_path / "mi1.npy")
    img = lightnet.render(str(xml), network="pathtrace", spp=spp)
    left = (slice(8, 24), slice(2, 15))    # the plastic quad
    m_ref, m_img = ref[left].mean(axis=(0, 1)), img[left].mean(axis=(0, 1))
    assert np.all(np.abs(m_img / m_ref - 1) < 0.01), (m_img, m_ref)
    for c in range(3):
        assert np.corrcoef(img[left][..., c].ravel(), ref[left][..., c].ravel())[0, 1] > 0.98
    assert np.sqrt(((img - ref) ** 2).mean()) <= 1.1 * np.sqrt(((ref1 - ref) ** 2).mean())
