"""Real scan data from ../shared/scenes: the Stanford bunny loads, traces and lights correctly."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from conftest import SCENES, cornell_doc, write_scene
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene

BUNNY = SCENES / "bunny" / "bunny.ply"


@pytest.mark.skipif(not BUNNY.exists(), reason="../shared/scenes/bunny not beside the checkout")
def test_bunny_in_the_cornell_box(tmp_path):
    # Mesh paths must stay inside the scene's folder, so the test scene sits beside a copy.
    shutil.copy(BUNNY, tmp_path / "bunny.ply")
    doc = cornell_doc()
    doc["camera"]["width"] = doc["camera"]["height"] = 64
    s = 4.0  # the bunny is ~0.16 m tall; scale it to ~0.6 and stand it on the floor (y = -1)
    doc["shapes"] = [sh for sh in doc["shapes"] if sh["type"] != "cube"] + [
        {"type": "mesh", "file": "bunny.ply", "material": "white",
         "to_world": [[s, 0, 0, 0.0], [0, s, 0, -1 - s * 0.0329874], [0, 0, s, 0], [0, 0, 0, 1]]}]
    sc = load_scene(write_scene(tmp_path, doc))
    assert len(sc.triangles) == 69451 + 6 * 2
    net = build_network(load_manifest("direct"), sc)
    img = Renderer(sc, net, RenderSettings(spp=2)).render().image
    assert np.isfinite(img).all()
    # World point (0, -0.7, 0), the bunny's middle, projects to pixel (32, 48): the hit there is the bunny.
    cam = sc.camera
    o, d = cam.generate_rays(np.array([32.5]), np.array([48.5]))
    h = sc.tracer.intersect(o, d)
    assert h.shape[0] == len(sc.shape_names) - 1
    # Lit from above, the bunny's body is clearly not black.
    assert img[46:50, 30:35].mean() > 0.02
