"""Record radii of the irradiance cache (issue 13, item 6, first part): limited by the record's own
gradient, and clamped by its neighbours (Krivanek et al. 2006)."""

from __future__ import annotations

import numpy as np

from lightnet.lighting.irradiance.gradients import IrradianceGradients, neighbour_clamped
from lightnet.lighting.irradiance.records import Records
from lightnet.network import build_network, parse_manifest
from lightnet.scene import load_scene

from helpers.scene_docs import scene_file

LUM = np.array([0.2126, 0.7152, 0.0722])


def cache(scene, **params):
    doc = {"output": "ig", "nodes": {"d": {"op": "direct"},
                                     "ig": {"op": "irradiance_gradients", "inputs": ["d"],
                                            "params": {"M": 4, "N": 12, **params}}}}
    net = build_network(parse_manifest(doc), scene)
    net.setup()
    return net.nodes["ig"]


def test_gradient_limit_bounds_every_radius(tmp_path):
    sc = load_scene(scene_file(tmp_path, 24))
    plain, limited = cache(sc), cache(sc, gradient_limit=True)
    r = limited.cache.records
    g = np.linalg.norm(np.einsum("c,bcx->bx", LUM, r.grad_t), axis=1)
    bound = np.maximum(np.where(g > 0, (r.E @ LUM) / np.where(g > 0, g, 1), np.inf), limited.min_spacing)
    assert np.all(r.R <= bound * (1 + 1e-12))
    # It bites: some records are smaller than the geometry alone would make them, so more are needed.
    assert np.any(bound < limited.max_spacing) and len(limited.cache) > len(plain.cache)


def test_neighbour_clamp_keeps_radii_from_jumping():
    old = Records(np.array([[0.0, 0, 0]]), np.array([[0.0, 0, 1]]), np.ones((1, 3)), np.array([0.1]),
                  np.zeros((1, 3, 3)), np.zeros((1, 3, 3)))
    new = Records(np.array([[0.3, 0, 0], [5.0, 0, 0]]), np.tile([0.0, 0, 1], (2, 1)), np.ones((2, 3)),
                  np.array([1.0, 1.0]), np.zeros((2, 3, 3)), np.zeros((2, 3, 3)))
    R = neighbour_clamped(old, new)
    # The first lies 0.3 from a record of radius 0.1: at most 0.4. The second has no neighbour in reach.
    np.testing.assert_allclose(R, [0.4, 1.0])


def test_neighbour_clamp_in_a_fill(tmp_path):
    sc = load_scene(scene_file(tmp_path, 24))
    ig = cache(sc, neighbour_clamp=True)
    r = ig.cache.records
    # R_i <= R_j + |P_i - P_j| for every record j inserted before i.
    d = np.linalg.norm(r.position[:, None] - r.position[None], axis=2)
    earlier = np.tril(np.ones_like(d, dtype=bool), -1)            # [i, j]: j < i
    assert np.all((r.R[:, None] <= r.R[None, :] + d + 1e-12) | ~earlier)
    # It bites: some radii were clamped (without it the bound fails for some pair).
    plain = cache(sc).cache.records
    dp = np.linalg.norm(plain.position[:, None] - plain.position[None], axis=2)
    assert np.any((plain.R[:, None] > plain.R[None, :] + dp) & np.tril(np.ones_like(dp, dtype=bool), -1))


def test_params_default_off():
    assert IrradianceGradients.PARAMS["gradient_limit"].default is False
    assert IrradianceGradients.PARAMS["neighbour_clamp"].default is False


def test_record_luminance_does_not_depend_on_the_rows_around_it():
    # Private records are made per bundle at render time, so a row's radius must not depend on which
    # other rows share its batch. A BLAS product (E @ LUM) rounds a row differently by its position
    # and the batch size (seen on this machine: 4 of 59,465 rows); the element-wise form cannot.
    from lightnet.lighting.irradiance.gradients import luminance
    E = np.random.default_rng(1).random((5000, 3)) * np.array([1e-3, 7, 0.3])
    full = luminance(E)
    for n in list(range(1, 70)) + [100, 127, 128, 129, 500, 1000, 4096]:
        for off in (0, 1, 2, 3, 5, 8, 13):
            assert np.array_equal(luminance(E[off:off + n]), full[off:off + n]), (n, off)
    np.testing.assert_allclose(full, E @ LUM, rtol=1e-15)
