"""The `lightnet` command: outputs, AOV layers, summary line, and clean errors (no tracebacks)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from PIL import Image

from helpers.scene_docs import scene_doc, scene_file, write_scene
from lightnet.io import read_exr


def lightnet(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "lightnet.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


def test_render_exr_with_aovs_and_png(tmp_path):
    scene = scene_file(tmp_path, 32)
    out = tmp_path / "o" / "img.exr"
    r = lightnet("render", scene, "--network", "direct", "--spp", 2, "-o", out, "--aovs", "--png", "--threads", 2)
    assert r.returncode == 0, r.stderr
    assert "samples/s" in r.stdout and "rays/s" in r.stdout
    assert "tiles" in r.stderr  # progress bar
    rgb, layers = read_exr(out)
    assert rgb.shape == (32, 32, 3) and set(layers) == {"direct"}
    # Beauty = emission seen directly + the direct node's layer.
    emission_free = rgb.max(axis=2) < 5
    np.testing.assert_allclose(rgb[emission_free], layers["direct"][emission_free], rtol=1e-6, atol=1e-6)
    png = np.asarray(Image.open(out.with_suffix(".png")))
    assert png.shape == (32, 32, 3) and png.max() == 255


def test_bad_scene_reports_path_without_traceback(tmp_path):
    doc = scene_doc()
    doc["shapes"][1]["to_world"] = [[0, 0, 0, 0]] * 3 + [[0, 0, 0, 1]]
    scene = write_scene(tmp_path, doc)
    r = lightnet("render", scene, "-o", tmp_path / "x.exr")
    assert r.returncode == 2
    assert "shapes[1].to_world: not invertible" in r.stderr and "Traceback" not in r.stderr


def test_bad_network_and_arguments(tmp_path):
    scene = scene_file(tmp_path, 8)
    r = lightnet("render", scene, "--network", "nonexistent-preset", "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "no preset named" in r.stderr and "Traceback" not in r.stderr
    r = lightnet("render", scene, "--spp", 0)
    assert r.returncode == 2 and "--spp must be >= 1" in r.stderr


def test_submit_checks_its_output_before_any_upload(tmp_path):
    # no server listens on port 9: the output must be refused before the client ever connects
    scene = scene_file(tmp_path, 8)
    (tmp_path / "a-dir.exr").mkdir()
    for out, said in ((tmp_path / "x.jpg", "unknown image format '.jpg'"),
                      (tmp_path / "a-dir.exr", "is a directory")):
        p = lightnet("submit", str(scene), "--server", "http://127.0.0.1:9", "-o", str(out))
        assert p.returncode == 2 and said in p.stderr and "Traceback" not in p.stderr, p.stderr
