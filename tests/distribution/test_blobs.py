"""A bundle asked of several remote nodes travels once (distribution/blobs.py), and never stale."""

from __future__ import annotations

import numpy as np
import pytest

from lightnet.distribution.blobs import BlobCache, BlobMissing, SentBlobs
from lightnet.distribution.keys import SessionKeys
from lightnet.lighting.bundle import RequestBundle

from lightnet.distribution.options import ClusterOptions
from lightnet.cluster.frames import FrameDispatcher

from helpers.cluster import FAST, embedded, left_behind, manifest, settings
from helpers.scene_docs import scene_file

C = {"placement": "cluster"}


def _bundle(n: int = 64, seed: int = 0) -> RequestBundle:
    g = np.random.default_rng(seed)
    d = g.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return RequestBundle(g.uniform(-0.5, 0.5, (n, 3)), d, d.copy(), np.zeros(n, np.int32),
                         np.arange(n, dtype=np.uint64))


def test_the_same_rows_are_stored_once_and_rows_changed_in_place_anew():
    sent = SentBlobs(SessionKeys("s").blobs("c"), "net")
    b = _bundle()
    k1, p1, _ = sent.use(b.arrays())
    k2, p2, _ = sent.use(b.subset(slice(0, len(b))).arrays())     # a view of the same rows
    assert p1 is not None and (k2, p2) == (k1, None)
    b.position[5, 1] += 1e-12                                      # same buffers, other contents
    k3, p3, _ = sent.use(b.arrays())
    assert k3 != k1 and p3 is not None


def test_a_blob_is_deleted_only_once_evicted_and_answered():
    sent = SentBlobs(SessionKeys("s").blobs("c"), "net", capacity=1)
    k1, _, _ = sent.use(_bundle(seed=1).arrays())
    k2, _, gone = sent.use(_bundle(seed=2).arrays())               # evicts k1, still awaited
    assert gone == [] and sent.pending_deletes() == []
    sent.release(k1)                                               # its request was answered
    assert sent.pending_deletes() == [k1]
    sent.release(k2)
    assert sent.pending_deletes() == []                            # k2 is still cached


def test_a_worker_fetches_a_blob_once_and_refuses_a_missing_one(redis_server):
    r = redis_server.client()
    b = _bundle(seed=3)
    sent = SentBlobs(SessionKeys("blobtest").blobs("c"), "net")
    key, payload, _ = sent.use(b.arrays())
    r.set(key, payload, px=60000)
    cache = BlobCache()
    got = cache.arrays(r, key, 1 << 20)
    r.delete(key)
    again = cache.arrays(r, key, 1 << 20)                          # from the cache: no second GET
    assert again is got and cache.fetched == 1 and cache.hits == 1
    assert set(got) == set(b.present)                              # no field the bundle does not carry (uv here)
    for f in b.present:
        # the blob carries the wire layout (float32 points and directions): the bundle's values rounded so
        assert got[f].tobytes() == b.for_op(b.present).arrays()[f].tobytes()
    with pytest.raises(BlobMissing):
        cache.arrays(r, key + "x", 1 << 20)


def test_a_combine_of_two_remote_nodes_sends_its_bundles_once(pool, redis_server, tmp_path):
    m = manifest("blobcombine", {"a": {"op": "direct", **C}, "b": {"op": "direct", "params": {"samples": 2}, **C},
                                 "sum": {"op": "combine", "inputs": ["a", "b"]}}, "sum")
    sp = scene_file(tmp_path, 24)
    st = settings()
    ref = embedded(sp, m, st)
    r = redis_server.client()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    blobs: set = set()

    def progress(res, done, total):   # while the frame runs: the bundles stored once, as blobs
        blobs.update(r.scan_iter(match=SessionKeys(coord.last_session).blobs("*") + "*"))
    res = coord.render(sp, m, st, progress)
    assert np.array_equal(res.image, ref) and res.image.mean() > 0
    assert blobs
    assert left_behind(r, coord.last_session) == []         # no blob outlives the session


def test_a_blob_fetched_again_is_checked_again(redis_server):
    # the host's "already checked" mark belongs to the fetched entry: once the entry has left the
    # cache, whatever Redis holds under the key now is new input and must pass the checks again
    r = redis_server.client()
    sent = SentBlobs(SessionKeys("blobtest").blobs("d"), "net")
    key, payload, _ = sent.use(_bundle(seed=4).arrays())
    r.set(key, payload, px=60000)
    cache = BlobCache(capacity=1)
    host = object()
    first = cache.arrays(r, key, 1 << 20)
    assert not cache.is_checked(key, first, host)
    cache.mark_checked(key, first, host)
    assert cache.is_checked(key, first, host) and not cache.is_checked(key, first, object())
    other, payload2, _ = sent.use(_bundle(seed=5).arrays())
    r.set(other, payload2, px=60000)
    cache.arrays(r, other, 1 << 20)                       # evicts the first entry
    again = cache.arrays(r, key, 1 << 20)                 # fetched anew
    assert again is not first and not cache.is_checked(key, again, host)
