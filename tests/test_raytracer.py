"""Rays hit known points on every shape type; shadow rays and offsets behave."""

from __future__ import annotations

import numpy as np

from helpers.scene_docs import write_scene
from lightnet.scene import load_scene


def scene_with(tmp_path, shapes, extra_files=None):
    for name, text in (extra_files or {}).items():
        (tmp_path / name).write_text(text)
    doc = {"camera": {"look_at": {"origin": [0, 0, 10], "target": [0, 0, 0]}, "fov": 40, "width": 8, "height": 8},
           "materials": {"w": {"type": "diffuse", "reflectance": 0.5}},
           "shapes": shapes, "emitters": [{"type": "point", "position": [0, 5, 5], "intensity": 1.0}]}
    return load_scene(write_scene(tmp_path, doc))


def rays(o, d):
    o = np.asarray(o, float).reshape(-1, 3)
    d = np.asarray(d, float).reshape(-1, 3)
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_rectangle_with_transform(tmp_path):
    # A rectangle scaled by 2 and moved to z = -3: hits at z = -3 inside |x|,|y| < 2, misses outside.
    m = [[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, -3], [0, 0, 0, 1]]
    sc = scene_with(tmp_path, [{"type": "rectangle", "to_world": m, "material": "w"}])
    o, d = rays([[0.5, -1.5, 5], [1.9, 1.9, 5], [2.1, 0, 5]], [[0, 0, -1]] * 3)
    h = sc.tracer.intersect(o, d)
    assert h.hit.tolist() == [True, True, False]
    np.testing.assert_allclose(h.position[:2], [[0.5, -1.5, -3], [1.9, 1.9, -3]], atol=1e-5)
    np.testing.assert_allclose(h.t[:2], 8.0, atol=1e-5)
    np.testing.assert_allclose(h.ng[:2], [[0, 0, 1], [0, 0, 1]])
    assert (h.shape[:2] == 0).all() and h.shape[2] == -1 and h.material[2] == -1


def test_cube_outward_normals(tmp_path):
    sc = scene_with(tmp_path, [{"type": "cube", "material": "w"}])
    o, d = rays([[5, 0.2, 0.1], [0, -5, 0.3], [0.1, 0.2, 5], [0, 0, 0]], [[-1, 0, 0], [0, 1, 0], [0, 0, -1], [0, 1, 0]])
    h = sc.tracer.intersect(o, d)
    assert h.hit.all()
    np.testing.assert_allclose(h.position[:3], [[1, 0.2, 0.1], [0, -1, 0.3], [0.1, 0.2, 1]], atol=1e-5)
    np.testing.assert_allclose(h.ng, [[1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 1, 0]], atol=1e-6)


def test_sphere_is_exact(tmp_path):
    sc = scene_with(tmp_path, [{"type": "sphere", "center": [1, 2, 3], "radius": 0.5, "material": "w"}])
    o, d = rays([[1, 2, 10], [1, 2, 3], [1.6, 2, 10]], [[0, 0, -1], [1, 0, 0], [0, 0, -1]])
    h = sc.tracer.intersect(o, d)
    assert h.hit.tolist() == [True, True, False]
    np.testing.assert_allclose(h.position[0], [1, 2, 3.5], atol=1e-12)
    np.testing.assert_allclose(h.position[1], [1.5, 2, 3], atol=1e-12)  # from inside, the far wall
    np.testing.assert_allclose(h.ng[:2], [[0, 0, 1], [1, 0, 0]], atol=1e-12)


def test_obj_mesh_and_nearest_of_several(tmp_path):
    obj = "v -1 -1 0\nv 1 -1 0\nv 0 1 0\nf 1 2 3\n"
    m = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 1]]
    sc = scene_with(tmp_path, [{"type": "mesh", "file": "tri.obj", "material": "w"},
                               {"type": "mesh", "file": "tri.obj", "material": "w", "to_world": m}],
                    {"tri.obj": obj})
    o, d = rays([[0, 0, 5], [0, 0, -5]], [[0, 0, -1], [0, 0, 1]])
    h = sc.tracer.intersect(o, d)
    assert h.shape.tolist() == [1, 0]
    np.testing.assert_allclose(h.position, [[0, 0, 1], [0, 0, 0]], atol=1e-5)


def test_occluded_respects_tmax_and_offset_avoids_self_hits(tmp_path):
    sc = scene_with(tmp_path, [{"type": "rectangle", "material": "w"}])
    o, d = rays([[0, 0, 2]] * 2, [[0, 0, -1]] * 2)
    assert sc.tracer.occluded(o, d, np.array([1.5, 2.5])).tolist() == [False, True]
    # Many rays leaving the surface at grazing and steep angles must not hit their own surface.
    rng = np.random.default_rng(1)
    n = 20000
    p = np.c_[rng.uniform(-0.99, 0.99, (n, 2)), np.zeros(n)]
    dirs = np.c_[rng.normal(size=(n, 2)), rng.uniform(1e-3, 1, n)]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ng = np.tile([0.0, 0, 1], (n, 1))
    h = sc.tracer.intersect(sc.offset(p, ng, dirs), dirs)
    assert not h.hit.any()
