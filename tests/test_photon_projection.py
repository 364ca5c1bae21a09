"""Projection maps (issue 13, item 2): caustic photons shot only toward the specular objects, their
power scaled so that the map is unbiased, and many more of the shot photons stored."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from helpers import oracles
from helpers.scene_docs import EXAMPLES, write_scene
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.photons.projection import aim, specular_bounds
from lightnet.lighting.photons.photonmap import PhotonMapOp
from lightnet.sampling.warp import cosine_hemisphere, to_world
from lightnet.scene import load_scene


def caustic_op(scene, seed=0, **params) -> PhotonMapOp:
    op = PhotonMapOp(scene, {"map": "caustic", **params}, [], NodeContext(name="caustic", seed=seed))
    op.setup()
    return op


@pytest.fixture(scope="module")
def caustics_scene():
    return load_scene(EXAMPLES / "caustics" / "scene.yaml")


def hits_any(x, d, centres, radii):
    """Rays x + t d (t > 0) that hit any of the spheres."""
    hit = np.zeros(len(x), dtype=bool)
    for c, r in zip(centres, radii):
        v = c - x
        b = np.einsum("ij,ij->i", v, d)
        disc = b * b - (np.einsum("ij,ij->i", v, v) - r * r)
        hit |= (disc >= 0) & (b + np.sqrt(np.maximum(disc, 0)) > 0)
    return hit


def test_bounds_cover_the_specular_shapes_only(caustics_scene):
    c, r = specular_bounds(caustics_scene)
    assert len(r) == 2    # the glass and the mirror sphere; walls and light are diffuse
    # Padded a little (by the ray offset) so grazing directions stay in, never shrunk.
    assert np.all(np.sort(r) >= [0.25, 0.33]) and np.all(np.sort(r) < [0.2502, 0.3302])


def test_jitted_aim_matches_the_numpy_reference(caustics_scene):
    b = specular_bounds(caustics_scene)
    rng = np.random.default_rng(3)
    m = 20000
    x = rng.uniform(-1, 1, (m, 3))
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    u1, u2 = rng.uniform(size=m), rng.uniform(size=m)
    for nn in (n, None):
        d0, f0, p0 = oracles.aim(x, nn, u1, u2, b)
        d1, f1, p1 = aim(x, nn, u1, u2, b)
        np.testing.assert_array_equal(p0, p1)
        np.testing.assert_allclose(f1, f0, rtol=1e-9, atol=1e-12)
        live = p0 & (f0 > 0)
        assert live.sum() > m / 4
        np.testing.assert_allclose(d1[live], d0[live], atol=1e-9)


@pytest.mark.parametrize("overlap", [False, True])
@pytest.mark.parametrize("point_light", [False, True])
def test_aimed_power_equals_the_power_that_reaches_the_bounds(overlap, point_light):
    """E_q[factor] must be the share of the light's direction density that hits a sphere, which
    plain emission estimates by counting hits. Overlapping spheres exercise the mixture density."""
    centres = np.array([[0.0, -1.0, 0.3], [0.25 if overlap else -0.9, -0.8, 0.2]])
    radii = np.array([0.3, 0.35])
    x = np.array([[0.1, 0.5, 0.0]])
    n = np.array([[0.3, -1.0, 0.1]])
    n /= np.linalg.norm(n)
    m = 400_000
    rng = np.random.default_rng(11)
    u = rng.uniform(size=(m, 2))
    xs, ns = np.repeat(x, m, axis=0), np.repeat(n, m, axis=0)
    d, f, projected = aim(xs, None if point_light else ns, u[:, 0], u[:, 1], (centres, radii))
    assert projected.all()
    # Every aimed photon that carries power does hit a sphere (the cones are tangent to them).
    assert hits_any(xs[f > 0], d[f > 0], centres, radii).all()
    v = rng.uniform(size=(m, 2))
    if point_light:
        z = 1 - 2 * v[:, 0]
        r = np.sqrt(1 - z * z)
        plain = np.stack([r * np.cos(2 * np.pi * v[:, 1]), r * np.sin(2 * np.pi * v[:, 1]), z], axis=1)
    else:
        plain = to_world(cosine_hemisphere(v[:, 0], v[:, 1]), ns)
    share = hits_any(xs, plain, centres, radii).mean()
    sd = np.sqrt(f.var() / m + share * (1 - share) / m)
    assert abs(f.mean() - share) < 4 * sd, (f.mean(), share, sd)
    assert share > 0.02


def test_caustic_map_with_projection_is_unbiased_and_stores_most_photons(caustics_scene):
    plain = caustic_op(caustics_scene, photons=300_000, projection=False)
    aimed = caustic_op(caustics_scene, photons=100_000)
    sp, sa = plain.stats["stored_per_shot"], aimed.stats["stored_per_shot"]
    assert sp < 0.1 and sa > 0.6, (sp, sa)
    # Both maps estimate the same caustic flux, on the floor and elsewhere.
    floor_p = plain.map.position[:, 1] < -0.999
    floor_a = aimed.map.position[:, 1] < -0.999
    for mp, ma in ((floor_p, floor_a), (~floor_p, ~floor_a)):
        Pp = plain.map.power[mp].astype(np.float64)
        Pa = aimed.map.power[ma].astype(np.float64)
        sd = np.sqrt((Pp ** 2).sum(axis=0) + (Pa ** 2).sum(axis=0))
        assert (np.abs(Pp.sum(axis=0) - Pa.sum(axis=0)) < 4 * sd).all(), (Pp.sum(axis=0), Pa.sum(axis=0), sd)


def test_a_light_inside_a_bound_is_emitted_as_without_projection(tmp_path):
    # A point light inside the glass sphere's bound: its photons cannot be aimed and go out as
    # the light emits them; the map's power must match the plain map's.
    doc = yaml.safe_load((EXAMPLES / "caustics" / "scene.yaml").read_text())
    doc = copy.deepcopy(doc)
    doc["shapes"][0].pop("emitter")
    doc["emitters"] = [{"type": "point", "position": [0.35, -0.45, 0.35], "intensity": [1.0, 1.0, 1.0]}]
    sc = load_scene(write_scene(tmp_path, doc))
    plain = caustic_op(sc, photons=40_000, projection=False)
    aimed = caustic_op(sc, photons=40_000)
    np.testing.assert_array_equal(plain.map.power, aimed.map.power)
    assert len(plain.map) > 1000
