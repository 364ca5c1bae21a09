"""Hostile input on the cluster: bundles with ids out of range or non-finite directions, garbage in
the tile-result stream, and a cluster that loses its only worker. Each ends in a dead letter or a
clear message; the workers survive and the frame equals the embedded render."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

from lightnet.distribution.channel import Channel
from lightnet.distribution.codec import Header, encode
from lightnet.distribution.link import connect
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import ClusterError
from lightnet.lighting.bundle import RequestBundle
from lightnet.scene import load_scene
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import RedisServer

from helpers.cluster import FAST, REPO, embedded, manifest, max_rel_diff, pathtrace_net, serving, settings
from helpers.scene_docs import scene_file

C = {"placement": "cluster"}


def _good(n=16):
    return RequestBundle(np.tile([0.0, 0.5, 0.5], (n, 1)), np.tile([0, 0, 1.0], (n, 1)),
                         np.tile([0, 0, 1.0], (n, 1)), np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))


def _with(b: RequestBundle, field: str, row: int, value) -> RequestBundle:
    arrays = {k: np.array(v) for k, v in b.arrays().items()}
    arrays[field][row] = value
    return RequestBundle(**arrays)


def _dead(r, key, stream=None):
    return [f for _, f in r.xrange(key) if stream is None or f[b"stream"].decode() == stream]


@contextmanager
def _direct_session(redis_server, workers_factory, tmp_path, network: str, size: int, st):
    """A lightop serving only ``network`` (direct, on the cluster) and a ready session of it at
    ``size`` x ``size``: yields (worker, manifest, scene path, session); the session is closed after."""
    _, (proc,) = serving(workers_factory, redis_server, network)
    m = manifest(network, {"d": {"op": "direct", **C}}, "d")
    sp = scene_file(tmp_path, size)
    s = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True, notice=None).open(
        sp, m, st)
    try:
        s.wait_ready()
        yield proc, m, sp, s
    finally:
        s.close()


def _kill_at_tile_2(proc):
    """A progress callback that kills ``proc`` (SIGKILL) once two tiles are done."""
    def progress(res, done, total):
        if done == 2 and proc.poll() is None:
            proc.kill()
    return progress


def test_bad_ids_and_directions_mid_frame_are_dead_lettered_at_once(redis_server, workers_factory, tmp_path):
    _, procs = serving(workers_factory, redis_server, "hostile", ("lightop", "lightop"))
    m = pathtrace_net("hostile")
    sp = scene_file(tmp_path, 32)
    st = settings(spp=4, tile=8)
    ref = embedded(sp, m, st)
    scene = load_scene(sp)
    n_mat = len(scene.materials.kind)
    g = _good()
    cases = [  # (bundle, what the dead letter must say)
        (_with(g, "material", 3, 2**31 - 1), rf"material: values must be in \[0, {n_mat}\).*got min 0 max 2147483647"),
        (_with(g, "material", 0, -5), rf"material: values must be in \[0, {n_mat}\).*got min -5 max 0"),
        (_with(g, "material", 7, -1), r"material: .*got min -1 max 0"),
        (_with(g, "material", 1, n_mat), rf"material: .*got min 0 max {n_mat}\b"),
        (_with(g, "position", 2, [np.nan, 0, 0]), r"position: values must be finite, 1 of 16 rows"),
        (_with(g, "wo", 5, [np.inf, 0, 0]), r"wo: values must be finite"),
        (_with(g, "normal", 4, [0, 0, 2.0]), r"normal: vectors must have unit length"),
        (_with(g, "wo", 9, [0, 0, 0.0]), r"wo: vectors must have unit length"),
        (_with(g, "position", 6, [1e300, 0, 0]), r"position: points must lie in the scene's box"),
    ]
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True, notice=None)
    s = coord.open(coord.store(sp, scene), m, st)
    try:
        s.wait_ready()
        r = connect(redis_server.url)
        ch = Channel(r, s.keys, "hostile", reply_timeout=60)
        sent = []

        def progress(res, done, total):
            if done == 2 and not sent:  # mid-frame, into both replicas' streams
                for i, (b, _) in enumerate(cases):
                    sent.append(ch.send(s.keys.replica("pt", i % 2), "pt", b.arrays(), len(b)))
        res = s.render_frame(progress)
        assert len(sent) == len(cases)
        for fut, (_, pattern) in zip(sent, cases):
            with pytest.raises(ClusterError, match=pattern):   # the caller hears why, at once
                fut.result(timeout=60)
        dead = _dead(r, s.keys.dead)
        assert len(dead) == len(cases), [f[b"reason"] for f in dead]
        assert all(f[b"delivered"] == b"1" for f in dead)      # not retried: no retry can fix it
        assert all(b"bad request bundle" in f[b"reason"] for f in dead)
        assert all(p.poll() is None for p in procs)             # no segfault, no worker lost
        differ = int((res.image != ref).any(axis=2).sum())
        assert differ == 0, f"{differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
        # and the workers still serve good bundles
        fut = ch.send(s.keys.replica("pt", 0), "pt", g.arrays(), len(g))
        assert fut.result(timeout=30).shape == (len(g), 3)
        ch.close()
    finally:
        s.close()


def test_garbage_tile_results_are_dead_lettered_and_their_tiles_redone(redis_server, workers_factory, tmp_path):
    st = settings(spp=2, tile=8)
    with _direct_session(redis_server, workers_factory, tmp_path, "tilejunk", 24, st) as (proc, m, sp, s):
        r = connect(redis_server.url)
        h = Header("data", "tilejunk", "renderer", "tile:0")
        junk = [
            b"\x93 not msgpack",                                                        # no tile to redo
            encode(h, {"rgb": np.ones((3, 3, 3))}, {"frame": 0, "index": 0}),          # wrong shape
            encode(h, {"rgb": np.full((8, 8, 3), np.nan)}, {"frame": 0, "index": 1}),  # NaN pixels
            encode(h, {"rgb": np.ones((8, 8, 3))}, {"frame": 0, "index": 999}),        # no such tile
            encode(h, {"rgb": np.ones((8, 8, 3))}, {"frame": "0", "index": 2}),        # frame not an int
            encode(h, {"rgb": np.ones((8, 8, 3))}, {"frame": 0, "index": 3, "camera_rays": "many"}),
        ]
        for j in junk:   # before the frame: the coordinator reads these before any real result
            r.xadd(s.keys.tile_results, {b"b": j})
        res = s.render_frame()
        dead = _dead(r, s.keys.dead, s.keys.tile_results)
        assert len(dead) == len(junk), [f[b"reason"] for f in dead]
        reasons = b" | ".join(f[b"reason"] for f in dead).decode()
        for part in ("undecodable tile result", "a.rgb: expected float (8, 8, 3)", "a.rgb: non-finite",
                     "m.index: 999 is not a tile", "m.frame", "m.camera_rays"):
            assert part in reasons, reasons
        assert s.report["tiles redone"] == 3      # tiles 0, 1 and 3 named themselves; handed out again
        assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5
        assert proc.poll() is None


def test_an_empty_cluster_says_so_and_fails_after_no_worker_timeout(tmp_path):
    with RedisServer(tmp_path) as srv:
        said = []
        coord = FrameDispatcher(srv.url, ClusterOptions(**{**FAST, "no_worker_timeout": 2.0}), local_renderer=True,
                            notice=said.append)
        sp = scene_file(tmp_path, 16)
        with pytest.raises(ClusterError, match="no lightop worker is connected"):
            coord.render(sp, pathtrace_net("empty", 1), settings(spp=1))
        assert any("no live worker serves node pt" in x for x in said), said


def test_the_only_worker_dies_mid_frame_a_new_one_finishes_it(redis_server, workers_factory, tmp_path):
    w, (first,) = serving(workers_factory, redis_server, "phoenix")
    m = pathtrace_net("phoenix", replicas=1)
    sp = scene_file(tmp_path, 40)
    st = settings(spp=4, tile=8)
    ref = embedded(sp, m, st)
    said, status = [], []
    noticed = threading.Event()
    started = []

    def notice(msg):
        said.append(msg)
        if "no live worker serves node pt" in msg:
            noticed.set()

    def replace():
        # A new worker only once the coordinator has said the node is unserved.
        if noticed.wait(60):
            started.append(w.start("lightop", "--network", "phoenix"))

    def progress(res, done, total):
        if done == total // 4 and first.poll() is None:
            first.kill()
            threading.Thread(target=replace, daemon=True).start()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**{**FAST, "no_worker_timeout": 120.0}),
                        local_renderer=True, notice=notice, status=status.append)
    t0 = time.monotonic()
    res = coord.render(sp, m, st, progress)
    assert first.wait(5) == -9 and started and started[0].poll() is None
    assert any("serves node pt again" in x for x in said), said
    assert any(x.startswith("no live worker serves node pt: ") for x in status), status   # the progress line
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ"
    assert time.monotonic() - t0 < 120


def test_the_cli_says_so_when_the_cluster_is_empty(tmp_path):
    with RedisServer(tmp_path) as srv:
        net = tmp_path / "net.yaml"
        net.write_text("network: cli-empty\noutput: pt\nnodes:\n  pt: {op: pathtrace, placement: cluster}\n")
        env = dict(os.environ, LIGHTNET_CLUSTER_OPTIONS=json.dumps({"no_worker_timeout": 2.0}))
        t0 = time.monotonic()
        p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene_file(tmp_path, 16)),
                            "--network", str(net), "--cluster", srv.url, "--spp", "1", "-o", str(tmp_path / "o.exr")],
                           capture_output=True, text=True, timeout=120, env=env, cwd=REPO)
        assert p.returncode == 2, p.stderr
        assert "lightnet: warning: no live worker serves node pt" in p.stderr
        assert "[waiting] no live worker serves node pt: " in p.stderr          # the progress line
        assert "lightnet: error: no lightop worker is connected" in p.stderr
        assert "Traceback" not in p.stderr
        assert time.monotonic() - t0 < 60


def test_a_tile_that_only_ever_comes_back_unusable_fails_the_frame(redis_server, workers_factory, tmp_path):
    st = settings(spp=1, tile=8)
    with _direct_session(redis_server, workers_factory, tmp_path, "tilebad", 16, st) as (_, _, _, s):
        r = connect(redis_server.url)
        bad = encode(Header("data", "tilebad", "renderer", "tile:0"), {"rgb": np.full((8, 8, 3), np.nan)},
                     {"frame": 0, "index": 0})
        for _ in range(4):   # more unusable results for tile 0 than it may be redone
            r.xadd(s.keys.tile_results, {b"b": bad})
        with pytest.raises(ClusterError, match=r"tile 0: 4 unusable results \(last: a.rgb: non-finite values\)"):
            s.render_frame()
        assert s.report["tiles redone"] == 3


def test_the_only_renderer_service_dies_mid_frame_the_coordinator_says_so(redis_server, workers_factory,
                                                                          tmp_path):
    _, (lightop, renderer) = serving(workers_factory, redis_server, "norender", ("lightop", "renderer"))
    m = pathtrace_net("norender", replicas=1)
    sp = scene_file(tmp_path, 40)
    said = []
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**{**FAST, "no_worker_timeout": 4.0}),
                        local_renderer=False, notice=said.append)
    with pytest.raises(ClusterError, match=r"no live worker has served the tiles .*start `lightnet serve renderer`"):
        coord.render(sp, m, settings(spp=4, tile=8), _kill_at_tile_2(renderer))
    assert renderer.wait(5) == -9 and lightop.poll() is None
    assert any("no live worker serves the tiles" in x for x in said), said


def test_renderer_services_gone_mid_frame_the_coordinator_renders_the_rest(redis_server, workers_factory, tmp_path):
    _, (lightop, renderer) = serving(workers_factory, redis_server, "takeover", ("lightop", "renderer"))
    m = pathtrace_net("takeover", replicas=1)
    sp = scene_file(tmp_path, 40)
    st = settings(spp=4, tile=8)
    ref = embedded(sp, m, st)
    said = []
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**{**FAST, "no_worker_timeout": 60.0}),
                        local_renderer=None, notice=said.append)   # auto: services if any are alive
    res = coord.render(sp, m, st, _kill_at_tile_2(renderer))
    assert renderer.wait(5) == -9
    assert any("rendering the remaining tiles in this process" in x for x in said), said
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ"
