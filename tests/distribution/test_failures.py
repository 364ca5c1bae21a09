"""The failure model: a killed worker loses nothing, poison bundles are dead-lettered while the
worker keeps serving, a Redis restart mid-frame fails the frame clearly and the workers survive."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import redis

from lightnet.distribution import slots
from lightnet.distribution.channel import Channel
from lightnet.distribution.codec import Header, encode
from lightnet.distribution.keys import GROUP, SESSIONS, SessionKeys
from lightnet.distribution.link import connect
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import ClusterError
from lightnet.lighting.bundle import RequestBundle
from lightnet.network import build_network
from lightnet.scene import load_scene
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import RedisServer, wait_until

from helpers import plugin_ops
from helpers.kill9 import KillWhileHolding
from helpers.cluster import FAST, cluster, embedded, manifest, max_rel_diff, pathtrace_net, serving, settings
from helpers.scene_docs import scene_file

C = {"placement": "cluster"}


def test_kill_9_of_a_worker_mid_frame_loses_nothing(redis_server, workers_factory, tmp_path):
    _, procs = serving(workers_factory, redis_server, "killnet", ("lightop", "lightop"))
    m = pathtrace_net("killnet")
    sp = scene_file(tmp_path, 48)
    st = settings(spp=6, threads=2, tile=8)
    ref = embedded(sp, m, st)
    r = redis_server.client()
    # The survivor is frozen meanwhile, so the victim is the only worker awake and the frame cannot
    # go on until it takes work: holding pending entries is then a matter of when, not whether.
    killer = KillWhileHolding(procs[0], lambda: _pending_of(r, procs[0].name, "killnet") > 0, freeze=[procs[1]])
    try:
        res, coord = cluster(redis_server.url, sp, m, st, progress=killer.progress)
    finally:
        killer.finish()
    assert killer.killed and procs[0].wait(5) == -9
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
    # End to end, either path may finish the frame (which one depends on when the kill lands);
    # each path is pinned down on its own by the two tests below.
    log = procs[1].log.read_text()
    assert "reclaimed" in log or "adopting orphaned" in log     # the survivor took over the dead one's work


def _pending_of(r, consumer: str, network: str) -> int:
    """Entries delivered to the consumer named ``consumer`` (a worker's id) in the streams of
    ``network``'s sessions, any group, and not acked yet."""
    n = 0
    for sid in (s.decode() for s, net in r.hgetall(SESSIONS).items() if net.decode() == network):
        for key in r.scan_iter(match=SessionKeys(sid).pattern, _type="STREAM"):
            try:
                n += sum(c["pending"] for g in r.xinfo_groups(key) for c in r.xinfo_consumers(key, g["name"])
                         if c["name"].decode() == consumer)
            except redis.ResponseError:
                if r.exists(key):        # only a stream deleted between SCAN and XINFO holds nothing
                    raise
    return n


def _floor_requests(n: int, start: int = 0) -> RequestBundle:
    rng = np.random.default_rng(start)
    pos = np.c_[rng.uniform(-0.9, 0.9, n), np.full(n, -1.0), rng.uniform(-0.9, 0.9, n)]
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    return RequestBundle(pos, up, up.copy(), np.zeros(n, np.int32), np.arange(start, start + n, dtype=np.uint64))


def _one_worker_session(redis_server, workers_factory, tmp_path, network: str, hold_other_slot: bool):
    """One worker, a session whose node ``d`` has two replicas: the worker serves one of them. With
    ``hold_other_slot`` a consumer "ghost" holds the other replica's slot (a stuck holder, or a spare
    that just claimed it), so nobody adopts that stream; without, the other slot is simply free."""
    w = workers_factory(redis_server.url)
    proc = w.start("lightop", "--network", network)
    m = manifest(network, {"d": {"op": "direct", **C, "replicas": 2}}, "d")
    sp = scene_file(tmp_path, 16)
    st = settings()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, m, st)
    r = connect(redis_server.url)
    k = s.keys
    other = None
    if hold_other_slot:
        other = next(i for i in (1, 0) if slots.claim(r, k.slot("d", i), "ghost", 600_000))
    ready = wait_until(lambda: [i for i in (0, 1) if r.hexists(k.ready, f"d:{i}")], 90, "the worker's replica")
    assert len(ready) == 1 and ready[0] != other
    served = ready[0]
    if other is None:
        other = 1 - served
        assert not r.exists(k.slot("d", other))      # free: the worker must adopt its stream
    local = build_network(m, load_scene(sp), seed=st.seed).nodes["d"]
    return proc, s, r, k, other, local


def test_a_dead_consumers_pending_bundles_are_reclaimed(redis_server, workers_factory, tmp_path):
    """Bundles delivered to a consumer that died, on a replica whose slot is still held (so no one
    adopts the stream), are only ever redone through XAUTOCLAIM after idle_ms."""
    proc, s, r, k, ghost, local = _one_worker_session(redis_server, workers_factory, tmp_path, "reclaimnet", True)
    try:
        ch = Channel(r, k, "reclaimnet", reply_timeout=90)
        stream = k.replica("d", ghost)
        bundles = [_floor_requests(8, 100 * i) for i in range(3)]
        futs = [ch.send(stream, "d", b.arrays(), len(b)) for b in bundles]
        taken = r.xreadgroup(GROUP, "ghost", {stream: ">"}, count=10)   # delivered, then the ghost dies
        assert len(taken[0][1]) == 3
        assert r.xpending(stream, GROUP)["consumers"] == [{"name": b"ghost", "pending": 3}]
        for b, f in zip(bundles, futs):
            np.testing.assert_array_equal(f.result(timeout=60), local.compute(b))
        assert proc.log.read_text().count(f"reclaimed {stream}") == 3
        assert "adopting orphaned" not in proc.log.read_text()
        wait_until(lambda: r.xpending(stream, GROUP)["pending"] == 0, 30, "the reclaimed entries' acks")
        ch.close()
    finally:
        s.close()


def test_a_free_replicas_undelivered_bundles_are_adopted(redis_server, workers_factory, tmp_path):
    """Bundles routed to a replica that nobody holds were never delivered, so XAUTOCLAIM cannot see
    them: only a sibling adopting the orphaned stream serves them."""
    proc, s, r, k, free, local = _one_worker_session(redis_server, workers_factory, tmp_path, "adoptnet", False)
    try:
        ch = Channel(r, k, "adoptnet", reply_timeout=90)
        stream = k.replica("d", free)
        bundles = [_floor_requests(8, 100 * i) for i in range(3)]
        futs = [ch.send(stream, "d", b.arrays(), len(b)) for b in bundles]
        for b, f in zip(bundles, futs):
            np.testing.assert_array_equal(f.result(timeout=60), local.compute(b))
        log = proc.log.read_text()
        assert "adopting orphaned streams" in log and stream in log
        assert f"reclaimed {stream}" not in log
        ch.close()
    finally:
        s.close()


def test_poison_bundles_go_to_the_dead_letter_stream_and_the_worker_keeps_serving(redis_server, workers_factory,
                                                                                   tmp_path):
    _, (proc,) = serving(workers_factory, redis_server, "poison")
    m = manifest("poison", {"d": {"op": "test_poisonable", **C}}, "d")
    sp = scene_file(tmp_path, 24)
    st = settings()
    scene = load_scene(sp)
    admin = redis_server.client()
    admin.hset(SESSIONS, "bogus-1", "poison")          # a malformed session must not hurt either
    admin.set(SessionKeys("bogus-1").record, b"{not json", px=60000)
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(coord.store(sp, scene), m, st)
    try:
        s.wait_ready()
        r = connect(redis_server.url)
        k = s.keys
        stream = k.replica("d", 0)
        r.xadd(stream, {b"b": b"\x93garbage that is not a bundle"})
        r.xadd(stream, {b"other": b"no payload field"})
        n = 4
        b = RequestBundle(np.zeros((n, 3)), np.tile([0, 0, 1.0], (n, 1)), np.tile([0, 0, 1.0], (n, 1)),
                          np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))
        foreign = Header("request", "another-network", "d", "x:1", reply_to=k.reply("x"))
        r.xadd(stream, {b"b": encode(foreign, b.arrays())})
        # passes every check, but the op fails on it at every attempt
        bad = RequestBundle(b.position, b.normal, b.wo, b.material, b.sample_id + plugin_ops.POISON)
        ch = Channel(r, k, "poison", reply_timeout=60)
        fut = ch.send(stream, "d", bad.arrays(), n)
        with pytest.raises(ClusterError, match="failed 3 times"):
            fut.result(timeout=60)
        wait_until(lambda: r.xlen(k.dead) >= 4, 30, "four dead letters")
        reasons = [f[b"reason"].decode() for _, f in r.xrange(k.dead)]
        assert len(reasons) == 4, reasons
        assert sum("undecodable bundle" in x for x in reasons) == 2
        assert any("another-network/d reached poison/d" in x for x in reasons)
        assert any("failed 3 times" in x and "RuntimeError: poisoned request" in x for x in reasons)
        assert r.xlen(stream) == 0      # nothing left behind, nothing stuck
        # the worker is still up and serves the next frame correctly
        fut = ch.send(stream, "d", b.arrays(), n)
        assert fut.result(timeout=30).shape == (n, 3)
        assert fut.meta["worker"] == proc.name and fut.meta["fill"] >= 0   # piggybacked load information
        res = s.render_frame()
        assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5
        assert proc.poll() is None
        assert "ignoring session: session bogus-1: malformed record" in proc.log.read_text()
        ch.close()
    finally:
        s.close()
        admin.hdel(SESSIONS, "bogus-1")


def test_redis_restart_mid_frame_fails_clearly_and_workers_survive(workers_factory, tmp_path):
    with RedisServer(tmp_path) as srv:
        w = workers_factory(srv.url)
        procs = [w.start("lightop") for _ in range(2)]
        w.wait_alive(srv.client(), "lightop", [p.name for p in procs])
        m = pathtrace_net("restart")
        sp = scene_file(tmp_path, 48)
        st = settings(spp=6, tile=8)
        restarted = threading.Event()

        def progress(res, done, total):
            if done == 3 and not restarted.is_set():
                srv.kill()
                srv.start()
                restarted.set()
        with pytest.raises(ClusterError, match="Redis lost the session"):
            cluster(srv.url, sp, m, st, progress=progress)
        assert restarted.is_set()
        assert all(p.poll() is None for p in procs)
        # the workers reconnect by themselves and serve the next session on the new Redis
        w.wait_alive(srv.client(), "lightop", [p.name for p in procs], timeout=30)
        small = settings(spp=2)
        res, _ = cluster(srv.url, scene_file(tmp_path, 24, "small.yaml"), m, small)
        assert max_rel_diff(res.image, embedded(tmp_path / "small.yaml", m, small)) <= 1e-5


def test_no_lightop_worker_fails_fast_with_a_clear_error(tmp_path):
    with RedisServer(tmp_path) as srv:
        # The message proves the fast path: the 90 s setup timeout would say "waited 90s for lighting setup".
        with pytest.raises(ClusterError, match="no lightop worker is connected .*waited 1s"):
            cluster(srv.url, scene_file(tmp_path, 16), pathtrace_net("lonely"), settings(spp=1), no_worker_timeout=1.0)


def test_a_session_whose_coordinator_died_is_cleaned_up_by_the_workers(redis_server, workers_factory):
    r = redis_server.client()
    w = workers_factory(redis_server.url)
    p = w.start("lightop")
    w.wait_alive(r, "lightop", [p.name])
    # What a crashed coordinator leaves: listed, its record expired, its streams still there.
    stream = SessionKeys("ghost-0001").replica("x", 0)
    r.hset(SESSIONS, "ghost-0001", "ghost")
    r.xadd(stream, {b"b": b"left behind"})
    wait_until(lambda: not r.hexists(SESSIONS, "ghost-0001") and not r.exists(stream),
               40, "the workers to end the ghost session", poll=0.2)
    assert p.poll() is None
