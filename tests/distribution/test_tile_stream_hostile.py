"""Issue 23, item 1: one bad entry in a session's tile stream does not fail the frame. Entries
that do not verify or decode are dead-lettered by the renderer and skipped by the coordinator
(only a dead letter of a tile this frame asked for fails it); the image equals the embedded
render. Unsigned and signed clusters (``LIGHTNET_CLUSTER_KEY``) both."""

from __future__ import annotations

import time

import msgpack
import pytest

from lightnet.distribution import integrity
from lightnet.distribution.link import connect
from lightnet.distribution.options import ClusterOptions
from lightnet.cluster.frames import FrameDispatcher

from helpers.cluster import FAST, embedded, manifest, max_rel_diff, serving, settings
from helpers.scene_docs import scene_file

KEY = "tile-stream-key-" + "0123456789abcdef"
OTHER = b"another-key-of-32-bytes-0123456789"


def _junk(signed: bool) -> list[dict]:
    good_shape = msgpack.packb([0, 0, 0, 0, 8, 8])
    junk = [{b"t": b"\x93 not msgpack"}, {b"x": b"no tile field"}, {b"t": b"a" * 400},
            {b"t": integrity.sign(msgpack.packb([0, 0, 0, 0, 99999, 99999]))},   # outside the image
            {b"t": integrity.sign(msgpack.packb(["frame", 1]))}]
    if signed:
        junk += [{b"t": good_shape},                                           # unsigned
                 {b"t": integrity.sign(good_shape, OTHER)}]                    # another key
    return junk


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_garbage_in_the_tile_stream_is_dead_lettered_and_the_frame_goes_on(redis_server, workers_factory,
                                                                           tmp_path, monkeypatch, signed):
    monkeypatch.delenv(integrity.ENV_KEY_FILE, raising=False)
    if signed:
        monkeypatch.setenv(integrity.ENV_KEY, KEY)   # this process and the workers started below
    else:
        monkeypatch.delenv(integrity.ENV_KEY, raising=False)
    net = f"tilejunk{int(signed)}"
    _, (proc,) = serving(workers_factory, redis_server, net)
    m = manifest(net, {"d": {"op": "direct", "placement": "cluster"}}, "d")
    sp = scene_file(tmp_path, 24)
    st = settings(spp=2, tile=8)
    s = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True, notice=None).open(sp, m, st)
    try:
        s.wait_ready()
        r = connect(redis_server.url)
        junk = _junk(signed)
        for j in junk:   # before the frame's own tiles: the renderer meets them first
            r.xadd(s.keys.tiles, j)
        res = s.render_frame()
        assert max_rel_diff(res.image, embedded(sp, m, st)) == 0.0
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and r.xlen(s.keys.dead) < len(junk):
            time.sleep(0.05)
        dead = [f for _, f in r.xrange(s.keys.dead) if f[b"stream"].decode() == s.keys.tiles]
        assert len(dead) == len(junk), [f[b"reason"] for f in dead]
        reasons = b" | ".join(f[b"reason"] for f in dead).decode()
        for part in ("tile: expected a short msgpack array", "outside the 24x24 image"):
            assert part in reasons, reasons
        if signed:
            assert "unsigned" in reasons and "bad signature" in reasons, reasons
        # the dead letters the frame saw were skipped (some may land after its last tile)
        assert s.report.get("bad tile requests", 0) <= len(junk)
        assert proc.poll() is None
        # and a second frame of the same session is whole too
        assert max_rel_diff(s.render_frame().image, res.image) == 0.0
    finally:
        s.close()
