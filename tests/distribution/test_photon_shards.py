"""Sharded photon maps on a real Redis (issue 20, items 4-5): the same manifest renders embedded
(unsharded), on the cluster unsharded, and with shards 2 and 3 (each worker holding one shard
and asking the others over their shard streams), all bit for bit the same image."""

from __future__ import annotations

import json
import re

import numpy as np

from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import wait_until
from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.options import ClusterOptions
from lightnet.distribution.placement import work_streams
from lightnet.network import parse_manifest

from helpers.cluster import FAST, cluster, embedded, left_behind, max_rel_diff, serving, settings
from helpers.kill9 import KillWhileHolding
from helpers.scene_docs import scene_file


def sharded_net(network: str, shards: int | None) -> dict:
    gm = {"op": "photonmap", "placement": "cluster",
          "params": {"map": "global", "exclude_direct": True, "photons": 12_000, "chunk_size": 3000, "k": 30,
                     "max_radius": {"scene": 0.05}}}
    if shards:
        gm["shards"] = shards
    return {"network": network, "output": "sum", "nodes": {
        "direct": {"op": "direct"}, "gm": gm, "sum": {"op": "combine", "inputs": ["direct", "gm"]}}}


def test_shard_streams_are_work_streams_named_by_session_keys():
    spec = parse_manifest(sharded_net("shk", 3), source="t").nodes["gm"]
    k = SessionKeys("shk-1")
    s = work_streams(k, spec)
    shard_streams = [k.shard("gm", j) for j in range(3)]
    assert shard_streams == ["ln:{shk-1:n:gm:s0}", "ln:{shk-1:n:gm:s1}", "ln:{shk-1:n:gm:s2}"]
    assert set(shard_streams) <= set(s) and all(x.startswith(k.data_prefix) for x in s)
    plain = parse_manifest(sharded_net("shk", None), source="t").nodes["gm"]
    assert not set(shard_streams) & set(work_streams(k, plain))


def test_a_sharded_map_renders_the_unsharded_image_bit_for_bit(redis_server, workers_factory, tmp_path):
    serving(workers_factory, redis_server, "shards", ("lightop", "lightop", "lightop"))
    sp = scene_file(tmp_path, 20)
    st = settings(spp=2, threads=2, tile=10)
    r = redis_server.client()
    ref = embedded(sp, parse_manifest(sharded_net("shards", 3), source="shards"), st)   # embedded: unsharded
    assert ref.mean() > 0
    for shards in (None, 2, 3):
        m = parse_manifest(sharded_net("shards", shards), source="shards")
        res, coord = cluster(redis_server.url, sp, m, st)
        differ = int((res.image != ref).any(axis=2).sum())
        assert differ == 0, f"shards {shards}: {differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
        lighting = coord.last_report["lighting"]
        n = shards or 1
        assert sorted(lighting) == [f"gm:{i}" for i in range(n)]
        assert len({v["worker"] for v in lighting.values()}) == n          # one shard per worker
        assert sum(v["ran"] for v in lighting.values()) == 4               # each chunk shot once, fanned out
        # a shard's finish_setup read the chunks one at a time from Redis (SetupResults); unsharded, all
        assert [v["streamed"] for v in lighting.values()] == [int(n > 1)] * n
        assert left_behind(r, coord.last_session) == []
    # every shard of the last frame (3) served searches from its stream, and none was dead-lettered
    assert not r.exists(SessionKeys(coord.last_session).dead)
    pattern = r"slot ln:\{" + re.escape(coord.last_session) + r"\}:slot:gm:(\d): gm#shard: (\d+) bundles"

    def shard_hosts():   # written when each worker leaves the session, just after the frame
        found = re.findall(pattern, "".join(p.read_text() for p in tmp_path.glob("lightop*.log")))
        return found if len(found) == 3 else None
    served = wait_until(shard_hosts, 15, "the shard hosts' log lines")
    assert sorted(i for i, n in served if int(n) > 0) == ["0", "1", "2"], served


def test_stats_name_every_shard_replica(redis_server, workers_factory, tmp_path):
    serving(workers_factory, redis_server, "shardst", ("lightop", "lightop"))
    sp = scene_file(tmp_path, 12)
    st = settings(spp=1, threads=2, tile=12)
    m = parse_manifest(sharded_net("shardst", 2), source="shardst")
    res, coord = cluster(redis_server.url, sp, m, st)
    assert np.isfinite(res.image).all() and res.image.mean() > 0
    report = json.loads(json.dumps(coord.last_report["lighting"]))
    assert sorted(report) == ["gm:0", "gm:1"]


def _pending(r, consumer: str, streams: list[str]) -> int:
    n = 0
    for st in streams:
        if r.exists(st):
            n += sum(c["pending"] for c in r.xinfo_consumers(st, "g") if c["name"].decode().startswith(consumer))
    return n


def test_kill_9_of_a_shard_replica_mid_frame_its_sibling_takes_over_and_the_image_is_identical(
        redis_server, workers_factory, tmp_path):
    """Shards have replicas: shards 2 x replicas 2 = 4 slots, slot i holds shard i % 2. A kill -9 of
    slot 1's worker (shard 1) while it holds searches or bundles: slot 3 (shard 1 too) redoes its
    pending searches from the shard's stream, a sibling adopts its node stream; same bits."""
    _, procs = serving(workers_factory, redis_server, "shardkill", ("lightop",) * 4)
    doc = sharded_net("shardkill", 2)
    doc["nodes"]["gm"]["replicas"] = 2
    m = parse_manifest(doc, source="shardkill")
    sp = scene_file(tmp_path, 32)
    st = settings(spp=4, threads=2, tile=8)
    ref = embedded(sp, m, st)
    r = redis_server.client()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, m, st)
    try:
        s.wait_ready()
        holder = r.get(s.keys.slot("gm", 1)).decode()
        victim = next(p for p in procs if p.name == holder)
        streams = [s.keys.shard("gm", 1), s.keys.replica("gm", 1)]
        killer = KillWhileHolding(victim, lambda: _pending(r, victim.name, streams) > 0)
        try:
            res = s.render_frame(killer.progress)
        finally:
            killer.finish()
    finally:
        s.close()
    assert killer.killed and victim.wait(5) == -9
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
    logs = "".join(p.log.read_text() for p in procs if p is not victim)
    assert "reclaimed" in logs      # a live replica redid the dead one's pending entries


def test_a_shard_without_a_worker_keeps_the_frame_from_starting(redis_server, workers_factory, tmp_path):
    """Fewer workers than replicas renders with those there are (issue 24), but not a sharded map
    missing a whole shard: its cell's photons are nowhere, so the frame waits and fails naming it."""
    import time

    import pytest

    from lightnet.errors import ClusterError
    serving(workers_factory, redis_server, "shards", ("lightop",))
    sp = scene_file(tmp_path, 8)
    m = parse_manifest(sharded_net("shards", 2), source="shards")
    t = time.monotonic()
    with pytest.raises(ClusterError, match=r"gm:1"):
        cluster(redis_server.url, sp, m, settings(spp=1, threads=1, tile=8), ready_timeout=8, no_worker_timeout=2)
    assert time.monotonic() - t < 60
