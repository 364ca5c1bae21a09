"""Transport pieces against a real Redis: XAUTOCLAIM's three-element reply, duplicate replies,
trimming, the scene store."""

from __future__ import annotations

import time

import msgpack
import numpy as np
import pytest

from lightnet.distribution.channel import Channel
from lightnet.distribution.codec import Header, decode, encode
from lightnet.distribution.keys import GROUP, SessionKeys, scene
from lightnet.distribution.link import connect, ensure_group, xautoclaim
from lightnet.errors import ClusterError
from lightnet.lighting.bundle import RequestBundle
from lightnet.cluster import scenestore
from lightnet.scene import load_scene

from helpers.scene_docs import scene_file


def test_xautoclaim_reply_has_three_elements_on_redis_7(redis_server):
    r = connect(redis_server.url)
    s = "t:claim"
    r.delete(s)
    ensure_group(r, s, GROUP)
    ensure_group(r, s, GROUP)              # idempotent
    a = r.xadd(s, {b"b": b"1"})
    b = r.xadd(s, {b"b": b"2"})
    r.xreadgroup(GROUP, "dead", {s: ">"}, count=2)
    r.xdel(s, b)                           # deleted while pending: Redis 7 reports it separately
    raw = r.xautoclaim(s, GROUP, "alive", 0, start_id="0-0", count=10)
    assert len(raw) == 3
    cursor, claimed, deleted = xautoclaim(r, s, GROUP, "alive", 0)
    assert [e[0] for e in claimed] == [a] and cursor == "0-0"
    pend = r.xpending_range(s, GROUP, min="-", max="+", count=10)
    assert [p["consumer"] for p in pend] == [b"alive"] and pend[0]["times_delivered"] >= 2


def test_a_reply_that_arrives_twice_is_dropped(redis_server):
    r = connect(redis_server.url)
    k = SessionKeys("dup-test")
    ch = Channel(r, k, "dup", caller="me")
    n = 3
    b = RequestBundle(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, np.int32),
                      np.arange(n, dtype=np.uint64))
    fut = ch.send("t:work", "x", b.arrays(), n)
    h = decode(r.xrange("t:work")[-1][1][b"b"]).header
    for value in (1.0, 2.0):                # the redone bundle's reply comes second
        reply = encode(Header("result", "dup", "x", h.bundle_id), {"radiance": np.full((n, 3), value)})
        r.xadd(ch.reply_stream, {b"b": reply})
    assert np.all(fut.result(timeout=10) == 1.0)
    deadline = time.monotonic() + 5
    while ch.stats.duplicates < 1 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert ch.stats.duplicates == 1
    deadline = time.monotonic() + 5
    while r.xlen(ch.reply_stream) > 1 and time.monotonic() < deadline:   # read replies are trimmed
        time.sleep(0.05)
    assert r.xlen(ch.reply_stream) <= 1
    ch.close()
    assert not r.exists(ch.reply_stream)


def test_reply_timeout_is_a_clear_error(redis_server):
    r = connect(redis_server.url)
    ch = Channel(r, SessionKeys("timeout-test"), "t", reply_timeout=0.5)
    n = 1
    b = RequestBundle(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, np.int32),
                      np.zeros(n, np.uint64))
    with pytest.raises(ClusterError, match="no reply .* within"):
        ch.send("t:nobody", "lonely", b.arrays(), n).result(timeout=10)
    ch.close()


def test_scene_is_stored_once_by_content_hash(redis_server, tmp_path):
    r = connect(redis_server.url)
    sp = scene_file(tmp_path, 16)
    d1 = scenestore.store_scene(r, sp)
    d2 = scenestore.store_scene(r, sp)
    assert d1 == d2 and len(d1) == 64
    other = scene_file(tmp_path, 17, "other.yaml")
    assert scenestore.store_scene(r, other) != d1
    local = scenestore.fetch_scene(r, d1, tmp_path / "cache")
    assert load_scene(local).camera.width == 16
    assert scenestore.fetch_scene(r, d1, tmp_path / "cache") == local      # cached
    with pytest.raises(ClusterError, match="64 hex digits"):
        scenestore.fetch_scene(r, "../../etc", tmp_path / "cache")
    with pytest.raises(ClusterError, match="not in Redis"):
        scenestore.fetch_scene(r, "0" * 64, tmp_path / "cache")
    bad = {"main": "scene.yaml", "files": {"scene.yaml": b"x", "../evil": b"y"}}
    digest = scenestore.digest(bad["files"], "scene.yaml")
    r.set(scene(digest), msgpack.packb(bad, use_bin_type=True))
    with pytest.raises(ClusterError, match="escapes"):
        scenestore.fetch_scene(r, digest, tmp_path / "cache2")
