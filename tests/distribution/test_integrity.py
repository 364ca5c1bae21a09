"""A cluster key (LIGHTNET_CLUSTER_KEY): bundles, tile results, sessions and tiles carry an HMAC;
unsigned or forged ones are refused, the real work is unaffected."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from lightnet.distribution import integrity
from lightnet.distribution.codec import Header, decode, encode
from lightnet.distribution.keys import SESSIONS, SessionKeys
from lightnet.distribution.link import connect
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import CodecError
from lightnet.cluster import session
from lightnet.cluster.frames import FrameDispatcher

from helpers.cluster import FAST, embedded, manifest, max_rel_diff, serving, settings
from helpers.scene_docs import scene_file

KEY = "k" * 16 + "0123456789abcdef"
OTHER = b"another-key-of-32-bytes-0123456789"


def _resign(signed: bytes, key: bytes | None) -> bytes:
    body = signed[len(integrity.MAGIC) + integrity.TAG:]
    return body if key is None else integrity.sign(body, key)


def test_sign_and_verify(monkeypatch):
    monkeypatch.delenv(integrity.ENV_KEY, raising=False)
    monkeypatch.delenv(integrity.ENV_KEY_FILE, raising=False)
    h = Header("data", "n", "x", "1")
    plain = encode(h, {"a": np.arange(3.0)})
    assert not plain.startswith(integrity.MAGIC)        # no key: nothing changes
    monkeypatch.setenv(integrity.ENV_KEY, KEY)
    with pytest.raises(CodecError, match="unsigned, but this cluster requires signatures"):
        decode(plain)
    signed = encode(h, {"a": np.arange(3.0)})
    assert np.array_equal(decode(signed).arrays["a"], np.arange(3.0))
    with pytest.raises(CodecError, match="bad signature"):
        decode(_resign(signed, OTHER))
    flipped = bytearray(signed)
    flipped[-1] ^= 1                                   # one bit of the body altered
    with pytest.raises(CodecError, match="bad signature"):
        decode(bytes(flipped))
    with pytest.raises(CodecError, match="unsigned"):
        decode(signed[:20])
    monkeypatch.setenv(integrity.ENV_KEY, "short")
    with pytest.raises(integrity.IntegrityError, match="at least 16 bytes"):
        encode(h)


def test_key_from_a_file(monkeypatch, tmp_path):
    monkeypatch.delenv(integrity.ENV_KEY, raising=False)
    (tmp_path / "key").write_text(KEY + "\n")
    monkeypatch.setenv(integrity.ENV_KEY_FILE, str(tmp_path / "key"))
    assert integrity.cluster_key() == KEY.encode()


def test_forged_sessions_tiles_and_bundles_are_refused(redis_server, workers_factory, tmp_path, monkeypatch):
    monkeypatch.setenv(integrity.ENV_KEY, KEY)          # this process (coordinator) and its workers
    monkeypatch.delenv(integrity.ENV_KEY_FILE, raising=False)
    _, (proc,) = serving(workers_factory, redis_server, "signed")
    m = manifest("signed", {"d": {"op": "direct", "placement": "cluster"}}, "d")
    sp = scene_file(tmp_path, 24)
    st = settings(spp=2, tile=8)
    r = connect(redis_server.url)
    # Forged sessions: one unsigned, one signed with another key, both otherwise valid.
    forged = {}
    for sid, key in (("signed-forged1", None), ("signed-forged2", OTHER)):
        rec = session.make_record(sid, m, "0" * 64, st, ClusterOptions(**FAST))
        body = json.dumps(rec.__dict__).encode()
        r.set(SessionKeys(sid).record, body if key is None else integrity.sign(body, key), px=60000)
        r.hset(SESSIONS, sid, "signed")
        forged[sid] = key
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True, notice=None)
    s = coord.open(sp, m, st)
    try:
        s.wait_ready()     # the signed session is served
        deadline = time.monotonic() + 30
        log = ""
        while time.monotonic() < deadline:
            log = proc.log.read_text()
            if "signed-forged1: unsigned" in log and "signed-forged2: bad signature" in log:
                break
            time.sleep(0.1)
        assert "ignoring session: session signed-forged1: unsigned" in log, log[-2000:]
        assert "ignoring session: session signed-forged2: bad signature" in log, log[-2000:]
        for sid in forged:
            assert not r.exists(SessionKeys(sid).slot("d", 0))     # nobody serves a forged session
        # A forged tile result that would pass every other check (right shape, finite), claiming tile 0,
        # and an unsigned one: both dead-lettered; tile 0 comes from the real renderer.
        tile = encode(Header("data", "signed", "renderer", "tile:0"), {"rgb": np.full((8, 8, 3), 7.0)},
                      {"frame": 0, "index": 0})
        r.xadd(s.keys.tile_results, {b"b": _resign(tile, OTHER)})
        r.xadd(s.keys.tile_results, {b"b": _resign(tile, None)})
        # A forged request bundle on the node's stream: dead-lettered by the worker.
        n = 4
        req = encode(Header("request", "signed", "d", "x:1", reply_to=s.keys.reply("x")),
                     {"position": np.zeros((n, 3)), "normal": np.tile([0, 0, 1.0], (n, 1)),
                      "wo": np.tile([0, 0, 1.0], (n, 1)), "material": np.zeros(n, np.int32),
                      "sample_id": np.arange(n, dtype=np.uint64)})
        r.xadd(s.keys.replica("d", 0), {b"b": _resign(req, OTHER)})
        res = s.render_frame()
        assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5
        assert not (res.image[:8, :8] == 7.0).all()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and r.xlen(s.keys.dead) < 3:
            time.sleep(0.1)
        dead = [(f[b"stream"].decode(), f[b"reason"].decode()) for _, f in r.xrange(s.keys.dead)]
        assert sorted(st_ for st_, _ in dead) == sorted([s.keys.tile_results] * 2 + [s.keys.replica("d", 0)]), dead
        reasons = " | ".join(x for _, x in dead)
        assert reasons.count("bad signature") == 2 and reasons.count("unsigned") == 1, reasons
        assert proc.poll() is None
    finally:
        s.close()
        for sid in forged:
            session.end(r, sid)
