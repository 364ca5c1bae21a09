"""Analytic checks: a white furnace for `pathtrace` and `direct`, and E = I cos(theta) / r^2 for point
lights and Lambert's polygon formula for an area light."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from helpers.scene_docs import write_scene
from lightnet.lighting.bundle import RequestBundle
from lightnet.network import build_network, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene

LE, RHO = 0.5, 0.5


def furnace_scene(tmp_path, size=16):
    """Camera at the centre of a closed sphere whose inner surface emits LE and reflects RHO."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    inward = trimesh.Trimesh(sphere.vertices, sphere.faces[:, ::-1], process=False)
    inward.export(tmp_path / "inside.obj")
    doc = {"camera": {"look_at": {"origin": [0.1, -0.2, 0.05], "target": [1, 0.3, 0.2]}, "fov": 90,
                      "width": size, "height": size},
           "materials": {"m": {"type": "diffuse", "reflectance": RHO}},
           "shapes": [{"type": "mesh", "file": "inside.obj", "material": "m",
                       "emitter": {"type": "area", "radiance": LE}}]}
    return load_scene(write_scene(tmp_path, doc))


def render(scene, network_doc, spp, threads=2):
    net = build_network(parse_manifest(network_doc), scene)
    net.setup()
    return Renderer(scene, net, RenderSettings(spp=spp, threads=threads)).render().image


def test_furnace_pathtrace_converges_to_le_over_one_minus_rho(tmp_path):
    sc = furnace_scene(tmp_path)
    img = render(sc, {"output": "p", "nodes": {"p": {"op": "pathtrace", "params": {"rr_depth": 3}}}}, spp=64)
    expected = LE / (1 - RHO)
    assert abs(img.mean() / expected - 1) < 0.01
    # Each pixel averages 64 paths; per-pixel noise stays well under 10 % in a furnace.
    assert np.abs(img / expected - 1).max() < 0.1


def test_furnace_direct_is_one_bounce(tmp_path):
    sc = furnace_scene(tmp_path)
    img = render(sc, {"output": "d", "nodes": {"d": {"op": "direct", "params": {"samples": 4}}}}, spp=16)
    # Seen emission LE plus one bounce of the enclosure's irradiance (pi LE) reflected: RHO * LE.
    assert abs(img.mean() / (LE + RHO * LE) - 1) < 0.01


def plane_scene(tmp_path, emitters=None, shapes_extra=()):
    doc = {"camera": {"look_at": {"origin": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0]}, "fov": 40,
                      "width": 4, "height": 4},
           "materials": {"m": {"type": "diffuse", "reflectance": [0.8, 0.5, 0.2]}},
           "shapes": [{"type": "rectangle", "material": "m",
                       "to_world": [[10, 0, 0, 0], [0, 10, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, *shapes_extra],
           "emitters": emitters or []}
    return load_scene(write_scene(tmp_path, doc))


def requests_on_plane(points):
    n = len(points)
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    return RequestBundle(np.asarray(points, float), up, up.copy(), np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))


def direct_op(scene, samples=1):
    net = build_network(parse_manifest({"output": "d", "nodes": {"d": {"op": "direct", "params": {"samples": samples}}}}), scene)
    return net.output


def test_point_light_inverse_square_cosine(tmp_path):
    light, intensity = np.array([0.3, -0.2, 1.5]), np.array([2.0, 3.0, 4.0])
    sc = plane_scene(tmp_path, [{"type": "point", "position": light.tolist(), "intensity": intensity.tolist()}])
    pts = np.c_[np.linspace(-3, 3, 25), np.linspace(2, -2, 25), np.zeros(25)]
    got = direct_op(sc).compute(requests_on_plane(pts))
    v = light - pts
    r2 = (v ** 2).sum(1)
    cos = v[:, 2] / np.sqrt(r2)
    expected = np.array([0.8, 0.5, 0.2]) / np.pi * intensity * (cos / r2)[:, None]
    np.testing.assert_allclose(got, expected, rtol=2e-7)   # float32 in and out of a node: the compact wire


def test_point_light_shadowed_by_blocker(tmp_path):
    blocker = {"type": "rectangle", "material": "m",
               "to_world": [[0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1]]}
    sc = plane_scene(tmp_path, [{"type": "point", "position": [0, 0, 2], "intensity": 1.0}], [blocker])
    got = direct_op(sc).compute(requests_on_plane([[0, 0, 0], [3, 0, 0]]))
    assert (got[0] == 0).all() and (got[1] > 0).all()


def polygon_irradiance(p, n, verts, radiance):
    """Lambert's formula: E at p (normal n) from a uniform polygon emitter of the given radiance."""
    r = verts - p
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    total = 0.0
    for i in range(len(r)):
        a, b = r[i], r[(i + 1) % len(r)]
        c = np.cross(a, b)
        total += np.arccos(np.clip(a @ b, -1, 1)) * (c @ n) / np.linalg.norm(c)
    return radiance * abs(total) / 2


@pytest.mark.parametrize("point", [[0, 0, 0], [0.7, -0.4, 0], [2.0, 1.0, 0]])
def test_area_light_matches_lambert_formula(tmp_path, point):
    # A 0.6 x 0.4 light at height 1, facing down (the rectangle's +z normal rotated to -z).
    m = [[0.3, 0, 0, 0.2], [0, -0.2, 0, 0.1], [0, 0, -1, 1.0], [0, 0, 0, 1]]
    light = {"type": "rectangle", "material": "m", "to_world": m, "emitter": {"type": "area", "radiance": 5.0}}
    sc = plane_scene(tmp_path, [], [light])
    n = 4000
    got = direct_op(sc, samples=64).compute(requests_on_plane(np.tile(point, (n, 1))))
    verts = np.array([[-0.1, -0.1, 1], [0.5, -0.1, 1], [0.5, 0.3, 1], [-0.1, 0.3, 1]])
    e = polygon_irradiance(np.array(point, float), np.array([0, 0, 1.0]), verts, 5.0)
    expected = np.array([0.8, 0.5, 0.2]) / np.pi * e
    # 256k shadow samples: the mean's standard error is far below the 1 % tolerance.
    np.testing.assert_allclose(got.mean(axis=0), expected, rtol=0.01)


def test_furnace_with_glass_and_mirror_inside_stays_constant(tmp_path):
    """Lossless specular objects in a furnace change nothing: camera chains through glass and mirror,
    NEE blocked by them, and caustic paths counted after specular bounces must balance exactly."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    trimesh.Trimesh(sphere.vertices, sphere.faces[:, ::-1], process=False).export(tmp_path / "inside.obj")
    doc = {"camera": {"look_at": {"origin": [0, 0, -0.8], "target": [0, 0, 1]}, "fov": 70, "width": 16, "height": 16},
           "materials": {"m": {"type": "diffuse", "reflectance": RHO}, "glass": {"type": "dielectric", "ior": 1.5},
                         "mirror": {"type": "mirror"}},
           "shapes": [{"type": "mesh", "file": "inside.obj", "material": "m", "emitter": {"type": "area", "radiance": LE}},
                      {"type": "sphere", "center": [-0.2, 0, 0.2], "radius": 0.3, "material": "glass"},
                      {"type": "sphere", "center": [0.35, 0.1, 0.3], "radius": 0.2, "material": "mirror"}]}
    sc = load_scene(write_scene(tmp_path, doc))
    img = render(sc, {"output": "p", "nodes": {"p": {"op": "pathtrace", "params": {"rr_depth": 3}}}}, spp=64)
    expected = LE / (1 - RHO)
    assert abs(img.mean() / expected - 1) < 0.02
    # Pixels looking through the glass sphere see the same constant radiance.
    assert abs(img[6:10, 8:12].mean() / expected - 1) < 0.05
