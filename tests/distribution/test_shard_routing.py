"""Routing a sharded photon map's bundles by position (issue 20, item 4's loose end): the caller's
mux (ShardMux) sends each request to a replica of the shard whose cell holds its position, read
from the plan the replicas publish in the session; the image stays the unsharded one, bit for bit."""

from __future__ import annotations

import re
from concurrent.futures import Future

import numpy as np

from lightnet.cluster.local import wait_until
from lightnet.distribution.shard_router import ShardMux, owners
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.photons.shards import Heap, Walk, split_plan
from lightnet.network import parse_manifest

from helpers.cluster import cluster, embedded, max_rel_diff, serving, settings
from helpers.scene_docs import scene_file

from distribution.test_photon_shards import sharded_net


def _plan(shards: int, n: int = 5000, seed: int = 3):
    pos = np.random.default_rng(seed).random((n, 3)).astype(np.float32)
    return split_plan(pos, shards)[0]


def test_owners_is_the_cell_a_search_enters_first():
    for shards in (2, 3, 4):
        plan = _plan(shards)
        q = np.random.default_rng(shards).random((4000, 3)) * 1.2 - 0.1   # some outside the map's box
        heap, walk = Heap.empty(len(q), 8), Walk.start(len(q), plan.levels)
        walk.advance(plan, q, 8, 0.01, heap, np.arange(len(q)))
        assert (walk.cell >= 0).all()
        np.testing.assert_array_equal(owners(plan, q), plan.owner[walk.cell])
        assert len(np.unique(owners(plan, q))) == shards


class _Target:
    """A replica stand-in that answers each row with its own index and its slot (no Redis: what is
    tested here is which slot the mux picks and the order of the merged result)."""

    def __init__(self, slot: int, preferred: int = 10_000):
        self.slot, self.window, self.preferred = slot, 4, preferred
        self.inflight = self.sent = 0
        self.got: list[np.ndarray] = []

    def submit(self, b: RequestBundle) -> Future:
        self.sent += 1
        self.got.append(b.position.copy())
        f: Future = Future()
        f.set_result(np.column_stack([b.position[:, 0], np.full(len(b), self.slot, float),
                                      b.sample_id.astype(float)]))
        return f

    def depth(self) -> float:
        return 0.0

    def alive(self) -> bool:
        return True


def _bundle(n: int, seed: int = 1) -> RequestBundle:
    p = np.random.default_rng(seed).random((n, 3))
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    # each row's id rides in sample_id, so the merged result shows every row back in its place
    return RequestBundle(p, up, up.copy(), np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))


def test_shard_mux_sends_each_row_to_a_replica_of_its_shard_and_keeps_the_order():
    plan = _plan(2)
    targets = [_Target(i, preferred=70) for i in range(4)]        # 2 shards x 2 replicas: slot i -> i % 2
    mux = ShardMux("gm", targets, 2, lambda: plan, window=4)
    b = _bundle(300)
    out = mux._route(b).result()
    own = owners(plan, b.position)
    np.testing.assert_array_equal(out[:, 0], b.position[:, 0])      # every row back in its place
    np.testing.assert_array_equal(out[:, 2], np.arange(300))
    np.testing.assert_array_equal(out[:, 1].astype(int) % 2, own)   # answered by a replica of its shard
    assert mux.routed == 300 and mux.unrouted == 0
    assert all(len(g) <= 70 for t in targets for g in t.got)         # the replica's preferred size holds


def test_shard_mux_without_a_plan_routes_as_a_plain_mux_and_asks_again():
    plan = _plan(2)
    have = [None]
    targets = [_Target(i) for i in range(2)]
    mux = ShardMux("gm", targets, 2, lambda: have[0], window=4)
    b = _bundle(50)
    out = mux._route(b).result()
    np.testing.assert_array_equal(out[:, 2], np.arange(50))
    assert mux.unrouted == 50 and mux.routed == 0
    have[0] = plan
    mux._tried = -1e9    # the retry interval passed
    out = mux._route(b).result()
    np.testing.assert_array_equal(out[:, 1].astype(int) % 2, owners(plan, b.position))


def _counts(tmp_path, session: str, workers: int) -> tuple[int, int]:
    """(lookups the node's replicas answered, shard visits of the frame that came over a shard
    stream), from the lines each worker logs when it leaves the session."""
    logs = lambda: "".join(p.read_text() for p in tmp_path.glob("lightop*.log"))   # noqa: E731
    node_pat = r"slot ln:\{" + re.escape(session) + r"\}:slot:gm:(\d): gm: \d+ bundles, (\d+) requests"
    shard_pat = (r"session " + re.escape(session)
                 + r": shard (\d) of gm: \d+ searches over its stream, (\d+) of them in frames")

    def lines():
        text = logs()
        node, shard = dict(re.findall(node_pat, text)), re.findall(shard_pat, text)
        return (node, shard) if len(node) == workers and len(shard) >= workers else None
    node, shard = wait_until(lines, 15, "the hosts' log lines")
    return sum(int(v) for v in node.values()), sum(int(v) for _, v in shard)


def test_routed_lookups_stay_on_their_shard_and_the_image_is_identical(redis_server, workers_factory, tmp_path):
    """2 shards on 2 workers: with routing (the default mux) few lookups cross to the other shard;
    with one shared stream (no routing: any replica takes any bundle) about half do; same bits."""
    serving(workers_factory, redis_server, "shroute", ("lightop", "lightop"))
    sp = scene_file(tmp_path, 20)
    st = settings(spp=2, threads=2, tile=10)
    m = parse_manifest(sharded_net("shroute", 2), source="shroute")
    ref = embedded(sp, m, st)
    fractions, remote = {}, {}
    for strategy in ("least-depth", "shared"):
        res, coord = cluster(redis_server.url, sp, m, st, strategy=strategy)
        differ = int((res.image != ref).any(axis=2).sum())
        assert differ == 0, f"{strategy}: {differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
        node, remote[strategy] = _counts(tmp_path, coord.last_session, 2)
        assert node > 0
        fractions[strategy] = remote[strategy] / node
    # Routed, a lookup crosses only where its ball meets the other cell (k = 30 of a small map: wide
    # balls); unrouted, also whenever its bundle was taken by the other shard's replica.
    assert fractions["least-depth"] < 0.15, fractions
    assert remote["least-depth"] < remote["shared"], fractions


def test_the_api_lists_replicas_and_shards_apart(redis_server, tmp_path):
    """The node listing shows the manifest's ``replicas`` (of each shard) and ``shards``, not their
    product (the node's replica slots)."""
    from helpers.coordinator import Coordinator
    doc = sharded_net("shapi", 3)
    doc["nodes"]["gm"]["replicas"] = 2
    assert parse_manifest(doc, source="shapi").nodes["gm"].replicas == 6       # 6 slots on the cluster
    with Coordinator(redis_server.url, tmp_path) as coord, coord.client() as http:
        got = http.post("/v1/networks/validate", json=doc)
        assert got.status_code == 200, got.text
        nodes = {n["name"]: n for n in got.json()["nodes"]}
        assert (nodes["gm"]["replicas"], nodes["gm"]["shards"]) == (2, 3)
        assert (nodes["direct"]["replicas"], nodes["direct"]["shards"]) == (1, 1)


def test_a_shard_whose_only_worker_died_is_noticed_by_name_and_the_frame_fails(redis_server, workers_factory,
                                                                                tmp_path):
    """Shard 1 of 2 loses its only worker (kill -9) after setup: the node as a whole still has a
    live worker (shard 0's), so only a watch per shard sees it. The coordinator says which shard
    has no live worker, then abandons the frame after no_worker_timeout, naming it."""
    import time

    import pytest

    from lightnet.cluster.frames import FrameDispatcher
    from lightnet.distribution.options import ClusterOptions
    from lightnet.errors import ClusterError

    from helpers.cluster import FAST
    _, procs = serving(workers_factory, redis_server, "shdead", ("lightop", "lightop"))
    m = parse_manifest(sharded_net("shdead", 2), source="shdead")
    sp = scene_file(tmp_path, 16)
    said: list[str] = []
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**{**FAST, "no_worker_timeout": 4.0}),
                            local_renderer=True, notice=said.append)
    r = redis_server.client()
    s = coord.open(sp, m, settings(spp=1, threads=1, tile=8))
    try:
        s.wait_ready()
        holder = r.get(s.keys.slot("gm", 1)).decode()
        victim = next(p for p in procs if p.name == holder)
        victim.kill()
        assert victim.wait(5) == -9
        t = time.monotonic()
        with pytest.raises(ClusterError, match=r"node gm shard 1 \(gm:1\) for \d+s \(no_worker_timeout"):
            s.render_frame()
        assert time.monotonic() - t < 60
    finally:
        s.close()
    assert any(x.startswith("no live worker serves node gm shard 1 (gm:1) ") for x in said), said
    assert not any("shard 0" in x for x in said), said
