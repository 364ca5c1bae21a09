"""The array functions of lightnet.sampling run the jitted scalar kernels; they equal the plain
numpy references (tests/helpers/oracles.py) bit for bit, so numpy and jitted code draw the same numbers."""

from __future__ import annotations

import numpy as np

from helpers import oracles
from lightnet.sampling.rng import mix64, uniform, uniforms
from lightnet.sampling.stream_keys import stream_key
from lightnet.sampling.warp import cosine_hemisphere, frame, to_world


def test_streams_equal_the_numpy_reference_bit_for_bit():
    key = stream_key(11, "node")
    g = np.random.default_rng(0)
    idx = np.concatenate([np.arange(1000, dtype=np.uint64),
                          g.integers(0, 2**64 - 1, 5000, dtype=np.uint64, endpoint=True),
                          np.array([2**64 - 1], dtype=np.uint64)])
    for first, count in ((0, 1), (3, 5), (40, 2)):
        u = uniforms(key, idx, first, count)
        assert u.shape == (len(idx), count)
        ref = oracles.uniform(key, idx[:, None], np.arange(first, first + count)[None, :])
        np.testing.assert_array_equal(u, ref)
        np.testing.assert_array_equal(uniform(key, idx, first + count - 1), ref[:, -1])
    # Signed and strided indices are taken as uint64, as before.
    np.testing.assert_array_equal(uniform(key, idx.astype(np.int64)[::3], 7), oracles.uniform(key, idx[::3], 7))
    np.testing.assert_array_equal(mix64(idx), oracles.mix64(idx))
    assert len(uniform(key, idx[:0], 0)) == 0


def test_frames_equal_the_numpy_reference_bit_for_bit():
    g = np.random.default_rng(1)
    n = g.normal(size=(5000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = np.concatenate([n, [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, -1.0, 0]]])
    t, s = frame(n)
    t_ref, s_ref = oracles.frame(n)
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_array_equal(s, s_ref)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, n), 0, atol=1e-15)
    np.testing.assert_allclose(np.cross(t, s), n, atol=1e-15)
    local = g.normal(size=n.shape)
    world = t_ref * local[:, :1] + s_ref * local[:, 1:2] + n * local[:, 2:3]
    np.testing.assert_array_equal(to_world(local, n), world)


def test_cosine_directions_equal_the_numpy_reference_bit_for_bit():
    u = np.random.default_rng(2).random((20000, 2))
    u[:3] = [[0.0, 0.0], [1.0 - 2**-53, 0.5], [0.25, 1.0 - 2**-53]]
    d = cosine_hemisphere(u[:, 0], u[:, 1])
    np.testing.assert_array_equal(d, oracles.cosine_hemisphere(u[:, 0], u[:, 1]))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-15)
    assert (d[:, 2] >= 0).all()
