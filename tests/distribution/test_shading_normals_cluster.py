"""A scene with shading normals on a real cluster: requests carry shading_normal (and wo) to the
workers, and the image is the embedded one bit for bit; the field is checked on the wire."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.cluster import cluster, embedded, manifest, settings
from test_shading_normals import sphere_scene


def test_a_smooth_scene_renders_the_same_on_the_cluster(tmp_path, pool, redis_server):
    yml, _ = sphere_scene(tmp_path, width=16)
    m = manifest("smooth", {"pt": {"op": "pathtrace", "params": {"max_depth": 3}, "placement": "cluster"},
                            "d": {"op": "direct", "placement": "cluster"},
                            "sum": {"op": "combine", "inputs": ["pt", "d"]}}, "sum")
    st = settings(spp=2)
    want = embedded(yml, m, st)
    got, _ = cluster(redis_server.url, yml, m, st)
    assert np.array_equal(got.image, want) and want.mean() > 0
    flat_yml, _ = sphere_scene(tmp_path, width=16, yaml_extra=", face_normals: true")
    assert not np.array_equal(embedded(flat_yml, m, st), want)   # the shading normals made a difference


def test_shading_normal_on_the_wire_is_checked_and_round_trips():
    from lightnet.distribution.codec import Header, decode, encode, request_arrays
    from lightnet.errors import CodecError
    from lightnet.lighting.bundle import RequestBundle

    n = 5
    g = np.random.default_rng(0)
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    sn = g.normal(size=(n, 3))
    sn /= np.linalg.norm(sn, axis=1, keepdims=True)
    b = RequestBundle(g.random((n, 3)), nrm, nrm, np.zeros(n, np.int32), np.arange(n, dtype=np.uint64), None, sn)
    hdr = Header(kind="request", network="n", node="x", bundle_id="b")
    back = request_arrays(decode(encode(hdr, RequestBundle.wire_arrays(b.arrays()))))
    assert np.array_equal(back["shading_normal"], sn.astype(np.float32).astype(np.float64))
    bad = RequestBundle.wire_arrays(b.arrays()) | {"shading_normal": np.zeros((n, 2), np.float32)}
    with pytest.raises(CodecError, match=r"a\.shading_normal: expected shape \(5, 3\)"):
        request_arrays(decode(encode(hdr, bad)))
    b.shading_normal[1] *= 2.0
    assert any(p.startswith("shading_normal") for p in b.problems({})), b.problems({})
    # a bundle without it still passes a receiver that names the whole layout (it is optional)
    RequestBundle(b.position, b.normal, b.wo, b.material, b.sample_id).require(RequestBundle.FIELDS)
