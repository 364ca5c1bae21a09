"""scene/textures.py: bitmap and checkerboard textures against closed forms and Mitsuba 3's own
``eval`` (scalar_rgb, in a child process: loaded beside numba it aborted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lightnet.errors import ValidationError
from lightnet.scene.checks import Problems
from lightnet.scene.textures import TextureDesc, TextureTable, load_image, read_texture, srgb_to_linear


def _png(path: Path, h=3, w=5, seed=1) -> np.ndarray:
    img = (np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8)
    Image.fromarray(img).save(path)
    return img


def test_srgb_decoding_matches_the_standard_curve(tmp_path):
    img = _png(tmp_path / "a.png")
    lin = load_image(tmp_path / "a.png")
    x = img / 255.0
    want = np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    assert np.allclose(lin, want, atol=1e-7)
    assert np.allclose(load_image(tmp_path / "a.png", raw=True), x, atol=1e-7)
    assert srgb_to_linear(np.array([1.0]))[0] == pytest.approx(1.0)


def test_nearest_bilinear_and_wrap_modes_closed_form(tmp_path):
    img = _png(tmp_path / "a.png", 4, 6, seed=3)
    lin = srgb_to_linear(img / 255.0)
    h, w = img.shape[:2]
    descs = [TextureDesc("bitmap", tmp_path / "a.png", filter="nearest", wrap=m) for m in ("repeat", "mirror", "clamp")]
    descs += [TextureDesc("bitmap", tmp_path / "a.png", filter="bilinear", wrap="repeat")]
    tab = TextureTable(descs)
    # nearest at texel centres, inside and one period outside
    for x in range(w):
        for y in range(h):
            u, v = (x + 0.5) / w, (y + 0.5) / h
            got = tab.eval(np.array([0, 0, 1, 2]), np.array([[u, v], [u + 1, v - 1], [u, v], [u, v]]))
            assert np.allclose(got, lin[y, x], atol=1e-6)
    # repeat vs mirror vs clamp just right of the image
    u, v = 1 + 0.5 / w, 0.5 / h
    got = tab.eval(np.array([0, 1, 2]), np.array([[u, v]] * 3))
    assert np.allclose(got[0], lin[0, 0], atol=1e-6)
    assert np.allclose(got[1], lin[0, w - 1], atol=1e-6)   # mirrored: the last column again
    assert np.allclose(got[2], lin[0, w - 1], atol=1e-6)   # clamped to the edge
    got = tab.eval(np.array([1, 2]), np.array([[1 + 1.5 / w, v], [-5.0, v]]))
    assert np.allclose(got[0], lin[0, w - 2], atol=1e-6)   # mirror: texel w + 1 reflects to w - 2
    assert np.allclose(got[1], lin[0, 0], atol=1e-6)
    # bilinear halfway between four texel centres
    u, v = 2.0 / w, 2.0 / h
    want = lin[1:3, 1:3].reshape(-1, 3).mean(axis=0)
    assert np.allclose(tab.eval(np.array([3]), np.array([[u, v]]))[0], want, atol=1e-6)
    # a constant (-1) is left to the caller; NaN uv reads texel (0, 0)'s neighbourhood, never out of bounds
    assert np.all(tab.eval(np.array([-1]), np.array([[0.3, 0.3]])) == 0)
    assert np.isfinite(tab.eval(np.array([3, 3]), np.array([[np.nan, 1e30], [-1e300, np.inf]]))).all()


def test_checkerboard_and_to_uv():
    m = np.eye(4)
    m[0, 0], m[1, 1], m[0, 3] = 4.0, 2.0, 0.1
    tab = TextureTable([TextureDesc("checkerboard", color0=np.array([1.0, 0, 0]), color1=np.array([0, 0, 1.0]),
                                    to_uv=m)])
    uv = np.random.default_rng(0).random((500, 2))
    uu, vv = 4 * uv[:, 0] + 0.1, 2 * uv[:, 1]
    same = ((uu - np.floor(uu)) > 0.5) == ((vv - np.floor(vv)) > 0.5)
    got = tab.eval(np.zeros(500, np.int64), uv)
    assert np.array_equal(got[:, 0] == 1.0, same) and np.array_equal(got[:, 2] == 1.0, ~same)
    assert np.allclose(tab.mean[0], [0.5, 0, 0.5])


def test_yaml_texture_errors_name_the_field(tmp_path):
    probs = Problems()
    assert read_texture({"type": "bitmap", "filename": "missing.png"}, "materials.a.reflectance", tmp_path, probs) is None
    assert read_texture({"type": "bitmap", "filename": "../x.png"}, "m", tmp_path, probs) is None
    (tmp_path / "bad.png").write_bytes(b"not a png")
    assert read_texture({"type": "bitmap", "filename": "bad.png", "wrap_mode": "spiral"}, "m2", tmp_path, probs) is None
    read_texture({"type": "checkerboard", "color0": 2}, "m3", tmp_path, probs)
    text = "\n".join(probs.items)
    assert "materials.a.reflectance.filename" in text and "no such file" in text
    assert "escapes the scene's folder" in text
    assert "m2.wrap_mode" in text and "m2.filename" in text and "cannot read image" in text
    assert "m3.color0" in text


_MITSUBA = r"""
import json, sys
import mitsuba as mi
mi.set_variant("scalar_rgb")
cases, uv = json.load(sys.stdin)
out = []
for d in cases:
    if "to_uv" in d:
        d["to_uv"] = mi.ScalarTransform4f(d["to_uv"])
    t = mi.load_dict(d)
    si = mi.SurfaceInteraction3f()
    row = []
    for u, v in uv:
        si.uv = mi.Point2f(u, v)
        row.append(list(t.eval(si)))
    out.append(row)
open(sys.argv[1], "w").write(json.dumps(out))
"""


def test_against_mitsuba_eval(tmp_path):
    pytest.importorskip("mitsuba")
    _png(tmp_path / "a.png", 7, 9, seed=5)
    Image.fromarray((np.random.default_rng(6).random((6, 4, 3)) * 255).astype(np.uint8)).save(tmp_path / "b.jpg",
                                                                                                quality=90)
    import OpenEXR
    exr = (np.random.default_rng(7).random((5, 8, 3)) * 3).astype(np.float32)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"RGB": exr}) as f:
        f.write(str(tmp_path / "c.exr"))
    m = np.eye(4)
    m[:2, :2] = [[2.0, 0.5], [-0.3, 1.5]]
    m[0, 3], m[1, 3] = 0.25, -0.4
    ours, theirs = [], []
    for fname, raw in (("a.png", False), ("a.png", True), ("b.jpg", False), ("c.exr", False)):
        for filt in ("bilinear", "nearest"):
            for wrap in ("repeat", "mirror", "clamp"):
                ours.append(TextureDesc("bitmap", tmp_path / fname, raw=raw, filter=filt, wrap=wrap, to_uv=m))
                theirs.append({"type": "bitmap", "filename": str(tmp_path / fname), "raw": raw, "filter_type": filt,
                               "wrap_mode": wrap, "to_uv": m.tolist()})
    ours.append(TextureDesc("checkerboard", to_uv=m, color0=np.array([0.9, 0.1, 0.3]),
                            color1=np.array([0.05, 0.6, 0.2])))
    theirs.append({"type": "checkerboard", "to_uv": m.tolist(),
                   "color0": {"type": "rgb", "value": [0.9, 0.1, 0.3]},
                   "color1": {"type": "rgb", "value": [0.05, 0.6, 0.2]}})
    uv = np.random.default_rng(8).uniform(-1.5, 2.5, (200, 2))
    res = subprocess.run([sys.executable, "-c", _MITSUBA, str(tmp_path / "mi.json")], input=json.dumps([theirs, uv.tolist()]),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    want = np.array(json.loads((tmp_path / "mi.json").read_text()))
    tab = TextureTable(ours)
    for t in range(len(ours)):
        got = tab.eval(np.full(len(uv), t), uv)
        # float32 in Mitsuba: 1e-5 relative; a uv on a texel or checker boundary may round either way
        close = np.isclose(got, want[t], rtol=2e-5, atol=2e-6).all(axis=1)
        assert close.mean() >= 0.99, (ours[t].filename, ours[t].filter, ours[t].wrap, np.abs(got - want[t]).max())


def test_scene_yaml_texture_rejects_unknown_key(tmp_path):
    from lightnet.scene.description import parse_scene

    _png(tmp_path / "a.png")
    doc = {"camera": {"look_at": {"origin": [0, 0, 5], "target": [0, 0, 0]}, "fov": 40, "width": 4, "height": 4},
           "materials": {"t": {"type": "diffuse", "reflectance": {"type": "bitmap", "filename": "a.png", "blur": 1}}},
           "shapes": [{"type": "rectangle", "material": "t", "emitter": {"radiance": 1}}]}
    with pytest.raises(ValidationError, match=r"materials\.t\.reflectance\.blur"):
        parse_scene(doc, tmp_path)


def test_a_textured_phong_is_checked_for_energy_by_its_mean(tmp_path):
    from lightnet.scene.scene import Scene
    from lightnet.scene.description import parse_scene

    Image.new("RGB", (2, 2), (255, 255, 255)).save(tmp_path / "white.png")
    doc = {"camera": {"look_at": {"origin": [0, 0, 5], "target": [0, 0, 0]}, "fov": 40, "width": 4, "height": 4},
           "materials": {"p": {"type": "phong", "specular_reflectance": 0.2,
                               "diffuse_reflectance": {"type": "bitmap", "filename": "white.png"}}},
           "shapes": [{"type": "rectangle", "material": "p", "emitter": {"radiance": 1}}]}
    with pytest.raises(ValidationError, match=r"materials\.p\.specular_reflectance: the texture's mean"):
        Scene(parse_scene(doc, tmp_path))
    doc["materials"]["p"]["specular_reflectance"] = 0.0
    sc = Scene(parse_scene(doc, tmp_path))
    assert sc.materials.texture[sc.materials.names.index("p")] == 0
    assert np.allclose(sc.materials.params[sc.materials.names.index("p"), 0:3], 1.0)   # the mean's row
