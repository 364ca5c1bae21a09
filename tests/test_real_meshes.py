"""Real scan data from ../shared/scenes: the Stanford bunny loads, traces and lights correctly.

The scans are part of the test data (../shared beside the checkout, as in CI): missing, the tests
fail rather than skip."""

from __future__ import annotations

import shutil

import numpy as np

from helpers.scene_docs import SCENES, scene_doc, write_scene
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.registry import get_op
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene

BUNNY = SCENES / "bunny" / "bunny.ply"


def test_bunny_in_the_cornell_box(tmp_path):
    # Mesh paths must stay inside the scene's folder, so the test scene sits beside a copy.
    shutil.copy(BUNNY, tmp_path / "bunny.ply")
    doc = scene_doc(width=64)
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


def _first_crossing(p: np.ndarray, q: np.ndarray, tris: np.ndarray, lo: float = 1e-6) -> np.ndarray:
    """Brute force, no Embree: the smallest t in (lo, 1) where a triangle crosses the segment
    p + t (q - p), or inf (Moller-Trumbore against every triangle, a few points at a time)."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    out = np.full(len(p), np.inf)
    for a in range(0, len(p), 32):
        o, d = p[a:a + 32, None, :], (q - p)[a:a + 32, None, :]
        pv = np.cross(d, e2)
        det = np.einsum("ijk,jk->ij", pv, e1)
        inv = 1.0 / np.where(np.abs(det) < 1e-300, 1e-300, det)
        tv = o - v0
        u = np.einsum("ijk,ijk->ij", tv, pv) * inv
        qv = np.cross(tv, e1)
        v = np.einsum("ijk,ijk->ij", np.broadcast_to(d, qv.shape), qv) * inv
        t = np.einsum("jk,ijk->ij", e2, qv) * inv
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > lo) & (t < 1)
        out[a:a + 32] = np.where(ok, t, np.inf).min(axis=1)
    return out


def test_bunny_direct_light_matches_the_closed_form(tmp_path):
    """The bunny alone under a point light, seen by camera rays at pixel centres. At every hit the
    `direct` op must give exactly what a point light gives a Lambertian surface:
    albedo / pi * I * max(0, n . w) / d^2 where the light is visible, 0 where it is not. The normal
    comes from the hit triangle's vertices and the visibility from a brute-force segment test over
    all 69451 triangles, both computed here, so a mesh lit wrongly (flipped or smoothed normals,
    shadow acne on the dense scan, a light leaking through it) shows. Hits whose shadow segment
    meets a triangle within its first 1 % are left out (a crease right beside the point: the
    renderer's ray offset may decide either way there)."""
    shutil.copy(BUNNY, tmp_path / "bunny.ply")
    s, light, intensity, albedo = 4.0, np.array([0.9, 0.6, 0.2]), 2.0, np.array([0.7, 0.5, 0.3])
    doc = {"camera": {"fov": 40, "width": 32, "height": 32,
                      "look_at": {"origin": [0.0, 0.2, 1.6], "target": [0.0, 0.25, 0.0], "up": [0, 1, 0]}},
           "materials": {"m": {"type": "diffuse", "reflectance": albedo.tolist()}},
           "shapes": [{"type": "mesh", "file": "bunny.ply", "material": "m",
                       "to_world": [[s, 0, 0, 0.0], [0, s, 0, -s * 0.0329874], [0, 0, s, 0], [0, 0, 0, 1]]}],
           "emitters": [{"type": "point", "position": light.tolist(), "intensity": [intensity] * 3}]}
    sc = load_scene(write_scene(tmp_path, doc))
    cam = sc.camera
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    o, d = cam.generate_rays(xs.ravel() + 0.5, ys.ravel() + 0.5)
    h = sc.tracer.intersect(o, d)
    i = np.nonzero(h.hit)[0]
    assert len(i) > 150                                   # the bunny fills a good part of the frame
    tri = sc.triangles[h.prim[i]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # The tracer's normal is the winding's (the file's front side), so one-sided materials see the right side.
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, h.ng[i]), 1.0, atol=1e-5)
    n = np.where((np.einsum("ij,ij->i", n, d[i]) < 0)[:, None], n, -n)   # the side the camera sees
    p = h.position[i]
    to_l = light - p
    dist = np.linalg.norm(to_l, axis=1)
    cos = np.einsum("ij,ij->i", n, to_l) / dist
    t = _first_crossing(p, np.broadcast_to(light, p.shape), sc.triangles)
    sure = t > 0.01
    lit = np.isinf(t) & (cos > 0)
    expected = np.where(lit[:, None], albedo / np.pi * intensity * np.maximum(cos, 0)[:, None] / dist[:, None] ** 2, 0)
    op = get_op("direct")(sc, {"samples": 1}, [], NodeContext("direct", seed=0))
    got = op.compute(RequestBundle(p, n, -d[i], h.material[i], np.arange(len(i), dtype=np.uint64)))
    # Both cases are well represented: lit, and shadowed by another part of the bunny.
    assert sure.mean() > 0.9 and (lit & sure).sum() > 60 and (np.isfinite(t) & sure & (cos > 0)).sum() > 10
    np.testing.assert_allclose(got[sure], expected[sure], rtol=1e-4, atol=1e-7)
