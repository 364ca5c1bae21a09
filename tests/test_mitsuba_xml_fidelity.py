"""What a Mitsuba file says is honoured or said (issue 21 item 9): near/far clip, the sampler's
sample_count, flip_normals on meshes, smooth normals said, hostile XML refused by defusedxml.

The clip and flip pictures are checked against Mitsuba 3 (scalar_rgb, in a child process as in
tests/test_bsdf_scenes.py) rendering the same XML files lightnet reads.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lightnet.api import scene_spp
from lightnet.errors import ValidationError
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene
from lightnet.scene.mitsuba_xml import read_mitsuba

ROOT = Path(__file__).resolve().parents[1]
N = 16


def _scene(body: str, sensor_extra: str = "", spp: int = 4, fov: float = 90) -> str:
    return f"""<?xml version="1.0"?>
<scene version="3.0.0">
  <integrator type="direct"/>
  <sensor type="perspective">
    <float name="fov" value="{fov}"/>{sensor_extra}
    <transform name="to_world"><lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
    <film type="hdrfilm"><integer name="width" value="{N}"/><integer name="height" value="{N}"/>
      <rfilter type="box"/></film>
  </sensor>
{body}
</scene>
"""


def _wall(z: float, rgb: str) -> str:
    """An emitting square, 20 wide, facing the camera (+z) at height z."""
    return (f'<shape type="rectangle"><transform name="to_world"><scale value="10"/><translate z="{z}"/>'
            f'</transform><emitter type="area"><rgb name="radiance" value="{rgb}"/></emitter></shape>')


_MITSUBA = """
import sys
import numpy as np
import mitsuba as mi
mi.set_variant("scalar_rgb")
for src in sys.argv[1:]:
    np.save(src + ".npy", np.asarray(mi.render(mi.load_file(src), seed=1), dtype=np.float64)[..., :3])
"""


def _mitsuba(paths: list[Path]) -> list[np.ndarray]:
    pytest.importorskip("mitsuba", reason="mitsuba not installed: pip install mitsuba for this check")
    subprocess.run([sys.executable, "-c", _MITSUBA, *map(str, paths)], check=True, timeout=300)
    return [np.load(str(p) + ".npy") for p in paths]


def _lightnet(path: Path) -> np.ndarray:
    sc = load_scene(path)
    net = build_network(load_manifest("direct"), sc, seed=0)
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=scene_spp(sc, None), seed=0, threads=2)).render().image
    net.close()
    return img


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_near_and_far_clip_as_mitsuba(tmp_path):
    """Clip distances are measured along the camera's axis (Mitsuba's perspective sensor): at fov 90
    a corner ray meets a plane 2 ahead at distance 3.5, so a radial clip would differ at the corners."""
    green, red = _wall(0, "0, 1, 0"), _wall(3, "1, 0, 0")  # red 2 ahead of the camera, green 5
    cases = {
        "near-default": _scene(green + red),                                           # red
        "near-2.5": _scene(green + red, '<float name="near_clip" value="2.5"/>'),      # green
        "far-5.05": _scene(green, '<float name="far_clip" value="5.05"/>'),            # green
        "far-4.95": _scene(green, '<float name="far_clip" value="4.95"/>'),            # black
    }
    paths = [_write(tmp_path, f"{k}.xml", v) for k, v in cases.items()]
    want = {"near-default": [1, 0, 0], "near-2.5": [0, 1, 0], "far-5.05": [0, 1, 0], "far-4.95": [0, 0, 0]}
    for p, theirs in zip(paths, _mitsuba(paths)):
        ours = _lightnet(p)
        expect = np.broadcast_to(np.array(want[p.stem], dtype=float), ours.shape)
        np.testing.assert_allclose(theirs, expect, atol=1e-3, err_msg=f"mitsuba {p.stem}")
        np.testing.assert_allclose(ours, expect, atol=1e-6, err_msg=f"lightnet {p.stem}")
    cam = read_mitsuba(paths[1]).doc["camera"]
    assert (cam["near_clip"], cam["far_clip"]) == (2.5, 1e4)  # Mitsuba's default far clip


def test_bad_clip_distances_are_errors(tmp_path):
    p = _write(tmp_path, "s.xml", _scene(_wall(0, "1"), '<float name="near_clip" value="3"/>'
                                         '<float name="far_clip" value="2"/>'))
    with pytest.raises(ValidationError, match="near_clip 3 and far_clip 2"):
        read_mitsuba(p)
    y = _write(tmp_path, "s.yaml", "camera: {fov: 40, width: 4, height: 4, near_clip: 2, far_clip: 1, look_at: "
               "{origin: [0, 0, 5], target: [0, 0, 0]}}\nshapes: [{type: rectangle, emitter: {radiance: [1, 1, 1]}}]\n")
    with pytest.raises(ValidationError, match=r"camera\.far_clip"):
        load_scene(y)


def test_sample_count_is_the_default_spp(tmp_path):
    p = _write(tmp_path, "s.xml", _scene(_wall(0, "1"), spp=3))
    sc = load_scene(p)
    assert sc.desc.camera.spp == 3
    assert scene_spp(sc, None) == 3 and scene_spp(sc, 5) == 5
    out = tmp_path / "o.exr"
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(p), "--network", "direct", "-o", str(out),
                        "--threads", "1"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"{N}x{N} 3 spp" in r.stdout, r.stdout
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(p), "--network", "direct", "-o", str(out),
                        "--threads", "1", "--spp", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and f"{N}x{N} 2 spp" in r.stdout, r.stdout + r.stderr
    # A YAML scene without camera.spp keeps 16.
    y = load_scene(ROOT / "examples" / "cornell-box" / "scene.yaml")
    assert y.desc.camera.spp is None and scene_spp(y, None) == 16
    bad = _write(tmp_path, "bad.xml", _scene(_wall(0, "1"), spp=0))
    with pytest.raises(ValidationError, match="sample_count"):
        read_mitsuba(bad)


_QUAD = "v -10 -10 0\nv 10 -10 0\nv 10 10 0\nv -10 10 0\nf 1 2 3\nf 1 3 4\n"  # counter-clockwise from +z


@pytest.mark.parametrize("flip", [False, True])
def test_flip_normals_on_a_mesh_emits_to_the_other_side(tmp_path, flip):
    (tmp_path / "quad.obj").write_text(_QUAD)
    body = (f'<shape type="obj" id="lamp"><string name="filename" value="quad.obj"/>'
            f'<boolean name="face_normals" value="true"/><boolean name="flip_normals" value="{str(flip).lower()}"/>'
            f'<emitter type="area"><rgb name="radiance" value="0.5, 1, 2"/></emitter></shape>')
    p = _write(tmp_path, "s.xml", _scene(body))
    ms = read_mitsuba(p)
    assert not any("flip_normals" in w for w in ms.warnings), ms.warnings
    want = np.zeros(3) if flip else np.array([0.5, 1, 2])
    theirs, = _mitsuba([p])
    ours = _lightnet(p)
    np.testing.assert_allclose(theirs.mean(axis=(0, 1)), want, atol=1e-3)
    np.testing.assert_allclose(ours, np.broadcast_to(want, ours.shape), atol=1e-6)


def test_flip_normals_in_yaml(tmp_path):
    (tmp_path / "quad.obj").write_text(_QUAD)
    for flip, lit in ((False, True), (True, False)):
        p = _write(tmp_path, "s.yaml", "camera: {fov: 40, width: 4, height: 4, look_at: {origin: [0, 0, 5], "
                   f"target: [0, 0, 0]}}}}\nshapes: [{{type: mesh, file: quad.obj, flip_normals: {str(flip).lower()}, "
                   "emitter: {radiance: [1, 1, 1]}}]\n")
        sc = load_scene(p)
        assert (sc.tri_normal[:, 2] > 0).all() == lit and (sc.tri_normal[:, 2] < 0).all() != lit
        assert (_lightnet(p).min() > 0.99) == lit


def test_smooth_normals_mitsuba_uses_are_kept_per_shape(tmp_path):
    (tmp_path / "quad.obj").write_text(_QUAD)
    body = ('<shape type="obj" id="smooth-one"><string name="filename" value="quad.obj"/></shape>'
            '<shape type="obj" id="flat-one"><string name="filename" value="quad.obj"/>'
            '<boolean name="face_normals" value="true"/></shape>')
    ms = read_mitsuba(_write(tmp_path, "s.xml", _scene(body + _wall(-1, "1"))))
    # Mitsuba's default (face_normals false: smooth) and the flat one, each kept; nothing left to say
    mesh = [s for s in ms.doc["shapes"] if s.get("type") == "mesh"]
    assert [s["face_normals"] for s in mesh] == [False, True]
    assert not [w for w in ms.warnings if "normals" in w], ms.warnings


# --- hostile XML, refused by defusedxml -----------------------------------------------------

LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [\n<!ENTITY lol "lol">\n'
          + "".join(f'<!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">\n' for i in range(1, 10))
          + ']>\n<scene version="3.0.0">&lol9;</scene>\n')


@pytest.mark.parametrize("text", [
    LAUGHS,
    '<?xml version="1.0"?>\n<!DOCTYPE scene [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n<scene>&x;</scene>\n',
    '<?xml version="1.0"?>\n<!DOCTYPE scene SYSTEM "http://example.invalid/evil.dtd">\n<scene/>\n',
], ids=["billion-laughs", "external-entity", "external-dtd"])
def test_entity_bombs_and_external_entities_are_refused_naming_the_file(tmp_path, text):
    p = _write(tmp_path, "hostile.xml", text)
    with pytest.raises(ValidationError) as exc:
        read_mitsuba(p)
    msg = str(exc.value)
    assert "hostile.xml" in msg and "DOCTYPE declarations are not accepted" in msg, msg
    assert "lollol" not in msg and "root:" not in msg  # nothing expanded, nothing read


# --- shapegroup / instance: flattened into world-space shapes ----------------------------------

_GROUP = """<shape type="shapegroup" id="g">
  <shape type="cube"><transform name="to_world"><scale value="0.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf></shape>
  <shape type="sphere"><point name="center" x="0" y="0.8" z="0"/><float name="radius" value="0.3"/></shape>
</shape>"""
_LIGHTS = ('<emitter type="point"><point name="position" x="0" y="3" z="4"/><rgb name="intensity" value="20"/></emitter>'
           '<shape type="rectangle"><transform name="to_world"><scale value="10"/><rotate x="1" angle="-90"/>'
           '<translate y="-0.5"/></transform><bsdf type="diffuse"/></shape>')


def _instances(placements: list[str]) -> str:
    return "".join(f'<shape type="instance" id="i{k}"><ref id="g"/><transform name="to_world">{t}</transform></shape>'
                   for k, t in enumerate(placements))


def test_instances_render_as_mitsuba_and_as_their_flattened_shapes(tmp_path):
    placements = ['<translate x="-1.2"/>', '<rotate y="1" angle="30"/><translate x="1.2" z="-0.5"/>']
    p = _write(tmp_path, "inst.xml", _scene(_GROUP + _LIGHTS + _instances(placements), spp=16, fov=45))
    ms = read_mitsuba(p)
    names = [s["name"] for s in ms.doc["shapes"]]
    assert names[0].startswith("rectangle@") and len(names) == 5 and names[1].startswith("i0/cube@")
    assert not any("shapegroup" in w or "instance" in w for w in ms.warnings), ms.warnings
    # The same shapes written out one by one in world space: the same picture, bit for bit.
    flat = "".join(
        f'<shape type="cube"><transform name="to_world"><scale value="0.5"/>{t}</transform>'
        f'<bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.5, 0.3"/></bsdf></shape>'
        f'<shape type="sphere"><point name="center" x="0" y="0.8" z="0"/><float name="radius" value="0.3"/>'
        f'<transform name="to_world">{t}</transform></shape>' for t in placements)
    q = _write(tmp_path, "flat.xml", _scene(_GROUP + _LIGHTS + flat, spp=16, fov=45))
    ours, hand = _lightnet(p), _lightnet(q)
    np.testing.assert_allclose(ours, hand, rtol=1e-9, atol=1e-12)
    theirs, = _mitsuba([p])
    assert ours.mean() > 0.05
    print("instances: lightnet/mitsuba mean - 1:", ours.mean(axis=(0, 1)) / theirs.mean(axis=(0, 1)) - 1)
    # Direct light from a point light: only the pixel positions are random; means within 2 %.
    np.testing.assert_allclose(ours.mean(axis=(0, 1)), theirs.mean(axis=(0, 1)), rtol=0.02)
    # One instance fewer is a different picture (the check can fail).
    r = _write(tmp_path, "one.xml", _scene(_GROUP + _LIGHTS + _instances(placements[:1]), spp=16, fov=45))
    assert abs(_lightnet(r).mean() - ours.mean()) > 0.02 * ours.mean()


def test_an_instance_without_a_shapegroup_is_an_error(tmp_path):
    p = _write(tmp_path, "s.xml", _scene(_wall(0, "1") + '<shape type="instance"><transform name="to_world">'
                                         '<translate x="1"/></transform></shape>'))
    with pytest.raises(ValidationError, match="instance: needs a <ref> to a"):
        read_mitsuba(p)


def test_vertex_normals_in_a_mesh_file_are_used(tmp_path):
    (tmp_path / "n.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\n")
    (tmp_path / "quad.obj").write_text(_QUAD)
    p = _write(tmp_path, "s.yaml", "camera: {fov: 40, width: 4, height: 4, look_at: {origin: [0, 0, 5], "
               "target: [0, 0, 0]}}\nshapes: [{type: mesh, name: normals, file: n.obj}, {type: mesh, name: plain, "
               "file: quad.obj, emitter: {radiance: [1, 1, 1]}}]\n")
    sc = load_scene(p)
    assert not [w for w in sc.warnings if "vertex normals" in w]
    # the file's vn shade the first mesh (scene/normals.py); the quad without vn keeps its face normal
    assert sc.has_shading_normals
    assert np.allclose(sc.tri_shading[sc.tri_shape == 0], [0, 0, 1])
    assert np.allclose(sc.tri_shading[sc.tri_shape == 1], sc.tri_normal[sc.tri_shape == 1][:, None, :])
