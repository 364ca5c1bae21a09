"""lighting/chains.py: rays followed through mirrors and glass to their first diffuse hits."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.scene_docs import EXAMPLES
from lightnet.lighting.chains import follow_specular
from lightnet.scene import load_scene
from lightnet.scene.materials import DIFFUSE

KEY = np.uint64(99)
DIM = 5


@pytest.fixture(scope="module")
def caustics():
    """The caustics example (glass sphere, mirror) and camera rays through a 64 x 64 grid of pixels."""
    scene = load_scene(EXAMPLES / "caustics" / "scene.yaml")
    cam = scene.camera
    xs, ys = np.meshgrid(np.linspace(0.5, cam.width - 0.5, 64), np.linspace(0.5, cam.height - 0.5, 64))
    origin, direction = cam.generate_rays(xs.ravel(), ys.ravel())
    return scene, origin, direction, np.arange(len(origin), dtype=np.uint64) * np.uint64(7)


def test_each_ray_ends_at_most_once_on_a_diffuse_surface_facing_it(caustics):
    scene, o, d, ids = caustics
    hits = follow_specular(scene, KEY, o, d, ids, DIM)
    assert len(hits) > 0.5 * len(o)
    assert len(np.unique(hits.ray)) == len(hits)
    assert np.all(scene.materials.kind[hits.material] == DIFFUSE)
    assert np.all(np.einsum("ij,ij->i", hits.normal, hits.wo) >= 0)
    assert np.array_equal(hits.sample_id, ids[hits.ray])
    assert np.all((hits.weight >= 0) & (hits.weight <= 1))
    assert hits.segments >= len(o)
    bundle = hits.bundle()
    assert len(bundle) == len(hits) and np.array_equal(bundle.position, hits.position)


def test_max_segments_cuts_the_chains_and_only_them(caustics):
    """One segment: only first hits that are diffuse; more segments add the chains through mirror
    and glass and leave the first hits as they were."""
    scene, o, d, ids = caustics
    first = follow_specular(scene, KEY, o, d, ids, DIM, max_segments=1)
    full = follow_specular(scene, KEY, o, d, ids, DIM)
    assert first.segments == len(o)
    assert len(full) > len(first)          # the example's glass and mirror are seen by the camera
    direct = np.isin(full.ray, first.ray)
    assert np.array_equal(full.ray[direct], first.ray)
    assert np.array_equal(full.position[direct], first.position)
    assert np.all(first.weight == 1.0)
    assert np.array_equal(first.first_t, full.first_t)


def test_a_ray_walks_the_same_chain_in_any_batch(caustics):
    """Random numbers are keyed by (key, sample id, dimension): splitting the rays changes nothing,
    and another Fresnel dimension changes the glass choices."""
    scene, o, d, ids = caustics

    def end_points(hits, n):
        out = np.full((n, 3), np.nan)
        out[hits.ray] = hits.position
        return out

    full = end_points(follow_specular(scene, KEY, o, d, ids, DIM), len(o))
    half = len(o) // 2
    part = end_points(follow_specular(scene, KEY, o[half:], d[half:], ids[half:], DIM), len(o) - half)
    assert np.array_equal(part, full[half:], equal_nan=True)
    other = end_points(follow_specular(scene, KEY, o, d, ids, DIM + 40), len(o))
    assert not np.array_equal(other, full, equal_nan=True)


def test_emission_is_added_only_when_asked(caustics):
    scene, o, d, ids = caustics
    emitted = np.zeros((len(o), 3))
    with_light = follow_specular(scene, KEY, o, d, ids, DIM, emitted=emitted)
    without = follow_specular(scene, KEY, o, d, ids, DIM)
    assert emitted.max() > 0                # the camera sees the light
    assert np.array_equal(with_light.position, without.position)
