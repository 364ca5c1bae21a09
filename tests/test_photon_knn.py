"""The jitted kd-tree of the photon maps (lighting/photons/knn.py) against scipy's cKDTree and the
numpy estimate it replaced (issue 13, item 5): the same neighbours, the same estimates."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lightnet.lighting.photons.kdtree_estimate import PhotonMap
from lightnet.lighting.photons.knn import PhotonTree


def reference_estimate(pos, dir_pow, p, n, k, max_radius, filt, cone_k=1.1):
    """The numpy estimate the kernel replaced (scipy query, gather, weights)."""
    k = min(k, len(pos))
    dist, ind = cKDTree(pos).query(p, k=k, distance_upper_bound=max_radius)
    dist, ind = dist.reshape(len(p), k), ind.reshape(len(p), k)
    found = np.isfinite(dist)
    r = np.maximum(np.where(found[:, -1], dist[:, -1], max_radius), 1e-9 * max_radius)
    g = dir_pow[np.where(found, ind, 0)]
    use = found & (np.einsum("ijk,ik->ij", g[..., :3], n.astype(np.float32)) < 0)
    d = np.where(found, dist, 0.0)
    rr = r[:, None]
    w = {"box": use * 1.0, "cone": use * (1 - d / (cone_k * rr)) / (1 - 2 / (3 * cone_k)),
         "epanechnikov": use * 2 * (1 - (d / rr) ** 2)}[filt]
    return (w[:, None, :] @ g[..., 3:].astype(np.float64))[:, 0] / (np.pi * r * r)[:, None], found.sum(axis=1)


@pytest.fixture(scope="module")
def photons():
    rng = np.random.default_rng(5)
    n = 40_000
    pos = rng.uniform(-1, 1, (n, 3))
    pos[: n // 2, 1] = -1.0                        # half on a floor, like a real map: many equal y
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    power = rng.uniform(0.1, 1.0, (n, 3))
    return pos, np.hstack([d, power]).astype(np.float32)


@pytest.mark.parametrize("filt", ["box", "cone", "epanechnikov"])
@pytest.mark.parametrize("k, radius", [(1, 0.5), (30, 0.05), (200, 0.2), (50, 10.0)])
def test_estimate_matches_the_numpy_reference(photons, filt, k, radius):
    pos, dp = photons
    rng = np.random.default_rng(k)
    q = pos[rng.integers(0, len(pos), 3000)] + rng.normal(scale=0.02, size=(3000, 3))
    nrm = rng.normal(size=(3000, 3))
    pm = PhotonMap(pos, dp[:, :3], dp[:, 3:])
    got, found = pm.flux_density(q, nrm, k, radius, filt, counts=True)
    ref, ref_found = reference_estimate(pos, dp, q, nrm, k, radius, filt)
    np.testing.assert_array_equal(found, ref_found)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * max(np.abs(ref).max(), 1.0))
    # (Epanechnikov at k = 1 weighs its only photon, the k-th, by 0: all zeros by design.)
    assert np.abs(ref).max() > 0 or (filt == "epanechnikov" and k == 1)


def test_coincident_photons_give_a_finite_estimate():
    # Which of two photons at the same place is "the k-th" is a tie either way; the estimate stays
    # finite even when all k sit on the request (r floored relative to max_radius).
    pos = np.zeros((50, 3))
    dp = np.tile(np.array([0, -1, 0, 1, 1, 1], dtype=np.float32), (50, 1))
    pm = PhotonMap(pos, dp[:, :3], dp[:, 3:])
    got, found = pm.flux_density(np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), 10, 0.1, "cone", counts=True)
    assert found[0] == 10 and np.isfinite(got).all() and (got > 0).all()


def test_unbounded_distances_match_scipy(photons):
    pos, dp = photons
    tree = PhotonTree(pos, dp)
    q = pos[::97]
    got, _ = tree.kth_distance(q, 12, skip_zero=True)
    ref, _ = cKDTree(pos).query(q, k=13)
    np.testing.assert_allclose(got, ref[:, 1:], rtol=1e-12)


def test_nearest_agreeing_site(photons):
    pos, dp = photons
    rng = np.random.default_rng(9)
    normal = dp[:, :3]
    value = rng.uniform(size=(len(pos), 3))
    tree = PhotonTree(pos, normal)
    q = pos[rng.integers(0, len(pos), 2000)] + rng.normal(scale=0.01, size=(2000, 3))
    qn = normal[rng.integers(0, len(pos), 2000)].astype(np.float64)
    got, ok = tree.nearest_agreeing(q, qn, value[tree.perm], 4, 0.05, 0.0)
    dist, ind = cKDTree(pos).query(q, k=4, distance_upper_bound=0.05)
    fin = np.isfinite(dist)
    safe = np.where(fin, ind, 0)
    agree = fin & (np.einsum("ijk,ik->ij", normal[safe], qn.astype(np.float32)) > 0.0)
    first = agree.argmax(axis=1)
    want_ok = agree.any(axis=1)
    np.testing.assert_array_equal(ok, want_ok)
    rows = np.nonzero(want_ok)[0]
    np.testing.assert_array_equal(got[rows], value[safe[rows, first[rows]]])
    assert want_ok.mean() > 0.3 and (~want_ok).any()


def test_tree_is_deterministic_and_handles_tiny_maps():
    rng = np.random.default_rng(2)
    pos = rng.uniform(size=(1000, 3))
    dp = rng.uniform(size=(1000, 6)).astype(np.float32)
    a, b = PhotonTree(pos, dp), PhotonTree(pos.copy(), dp.copy())
    np.testing.assert_array_equal(a.perm, b.perm)
    for n in (1, 2, 9):
        pm = PhotonMap(pos[:n], dp[:n, :3], -np.abs(dp[:n, 3:]) + 1)
        got, found = pm.flux_density(pos[:3], -dp[:3, :3].astype(np.float64), 5, 2.0, "box", counts=True)
        ref, ref_found = reference_estimate(pos[:n], pm._dir_pow, pos[:3], -dp[:3, :3].astype(np.float64), 5, 2.0, "box")
        np.testing.assert_array_equal(found, ref_found)
        np.testing.assert_allclose(got, ref, rtol=1e-9)
    empty = PhotonMap(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    assert empty.flux_density(pos[:4], pos[:4], 5, 1.0).shape == (4, 3)
