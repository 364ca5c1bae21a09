"""A textured scene on a real cluster: the scene store carries its texture (a worker without it
could not draw the scene), requests carry uv, and the image is the embedded one bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from lightnet.jobs.intake import intake, stored_files
from lightnet.jobs.limits import Limits
from lightnet.scene.dependencies import scene_files

from helpers.cluster import cluster, embedded, manifest, settings
from test_textured_scenes import textured_scene


def test_the_store_carries_the_texture(tmp_path, redis_server):
    yml, _ = textured_scene(tmp_path, width=16)
    files = scene_files(yml)
    assert set(files) == {"scene.yaml", "tex.png"}
    info = intake(redis_server.client(), files, "scene.yaml", Limits())
    main, stored = stored_files(redis_server.client(), info["id"])
    assert main == "scene.yaml" and stored["tex.png"] == (tmp_path / "tex.png").read_bytes()


def test_a_textured_scene_renders_the_same_on_the_cluster(tmp_path, pool, redis_server):
    yml, _ = textured_scene(tmp_path, width=16)
    m = manifest("texscene", {"pathtrace": {"op": "pathtrace", "params": {"max_depth": 3}, "placement": "cluster"}},
                 "pathtrace")
    st = settings(spp=2)
    want = embedded(yml, m, st)
    got, _ = cluster(redis_server.url, yml, m, st)
    assert np.array_equal(got.image, want)
    right = want[4:12, 9:15]   # the checkerboard drawn on the workers too: red and blue cells
    assert (right[..., 0] > right[..., 2]).any() and (right[..., 2] > right[..., 0]).any()


def test_uv_on_the_wire_is_checked_and_round_trips():
    from lightnet.distribution.codec import Header, decode, encode, request_arrays
    from lightnet.errors import CodecError
    from lightnet.lighting.bundle import RequestBundle

    n = 5
    g = np.random.default_rng(0)
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    b = RequestBundle(g.random((n, 3)), nrm, nrm, np.zeros(n, np.int32), np.arange(n, dtype=np.uint64), g.random((n, 2)))
    hdr = Header(kind="request", network="n", node="x", bundle_id="b")
    back = request_arrays(decode(encode(hdr, RequestBundle.wire_arrays(b.arrays()))))
    assert np.array_equal(back["uv"], b.uv.astype(np.float32).astype(np.float64))
    bad = RequestBundle.wire_arrays(b.arrays()) | {"uv": np.zeros((n, 3), np.float32)}
    with pytest.raises(CodecError, match=r"a\.uv: expected shape \(5, 2\)"):
        request_arrays(decode(encode(hdr, bad)))
    b.uv[2, 0] = np.nan
    assert any(p.startswith("uv: values must be finite") for p in b.problems({}))
    # a bundle without uv still passes a receiver that names the whole layout (uv is optional)
    RequestBundle(b.position, b.normal, b.wo, b.material, b.sample_id).require(RequestBundle.FIELDS)
