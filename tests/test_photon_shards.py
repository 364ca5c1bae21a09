"""Sharded photon maps (issue 20, items 4-5), in one process: the split into cells of the balanced
kd-tree's top levels, the search carried from shard to shard, and the ``shards`` manifest field.
Every lookup must give the unsharded tree's bits (neighbours, their heap order, the estimate)."""

from __future__ import annotations

import copy
import logging
import weakref

import numpy as np
import pytest

from helpers.scene_docs import CORNELL
from lightnet.errors import ValidationError
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.photons.kdtree_estimate import PhotonMap
from lightnet.lighting.photons.knn import PhotonTree
from lightnet.lighting.photons.photonmap import PhotonMapOp
from lightnet.lighting.photons.shards import (Heap, PhotonShard, ShardedPhotonMap, Sharding, Walk, split_plan,
                                              state_arrays, state_problems, top_levels)
from lightnet.network import build_network, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene.description import load_scene_file
from lightnet.scene.scene import Scene


@pytest.fixture(scope="module")
def photons():
    """40k photons, half of them on one plane (many equal coordinates, as on a real floor)."""
    rng = np.random.default_rng(5)
    n = 40_000
    pos = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    pos[: n // 2, 1] = -1.0
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    power = rng.uniform(0.1, 1.0, (n, 3))
    return pos, np.hstack([d, power]).astype(np.float32)


@pytest.fixture(scope="module")
def queries(photons):
    pos, _ = photons
    rng = np.random.default_rng(11)
    return (pos[rng.integers(0, len(pos), 3000)] + rng.normal(scale=0.02, size=(3000, 3)),
            rng.normal(size=(3000, 3)))


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


# --- the split --------------------------------------------------------------------------------

@pytest.mark.parametrize("shards, levels", [(1, 0), (2, 1), (3, 3), (4, 2), (5, 5), (8, 3)])
def test_top_levels_give_each_shard_at_most_its_share_plus_15_percent(shards, levels):
    assert top_levels(1_000_000, shards) == levels
    cells = 1 << levels
    assert -(-cells // shards) / cells <= 1.15 / shards


def test_a_small_map_gets_fewer_cells_and_no_top_leaf():
    for n in (0, 1, 8, 9, 17, 40, 100):
        for shards in (2, 3, 4):
            plan, order = split_plan(np.random.default_rng(n).uniform(size=(n, 3)).astype(np.float32), shards)
            assert sorted(order.tolist()) == list(range(n))
            assert (plan.dim >= 0).all()   # every top node splits (a leaf there would own photons)
            assert plan.cell_hi[-1] == n if plan.cells else True


@pytest.mark.parametrize("shards", [1, 2, 3, 4, 5])
def test_the_cells_are_the_whole_trees_subtrees(photons, shards):
    pos, dp = photons
    whole = PhotonTree(pos.astype(np.float64), dp)
    sm = ShardedPhotonMap.in_process(pos, dp[:, :3], dp[:, 3:], shards)
    cells = [t for s in sm.sharded.shards for _, (_, t) in sorted(s.cells.items())]
    assert same_bits(np.concatenate([t.position for t in cells]), whole.position)
    assert same_bits(np.concatenate([t.dir_pow for t in cells]), whole.dir_pow)
    # each shard holds its share of the photons, no more
    sizes = [len(s) for s in sm.sharded.shards]
    assert sum(sizes) == len(pos) and max(sizes) <= (1 / shards + 0.15) * len(pos)


def test_a_tree_built_in_place_is_the_copying_build_array_for_array(photons):
    pos, dp = photons
    for n, size in ((len(pos), None), (9_999, None), (5_000, 4095)):   # size: a cell's, deeper than its own
        ref = PhotonTree(pos[:n].astype(np.float64), dp[:n], size=size)
        mine_pos, mine_dp = pos[:n].astype(np.float64), dp[:n].copy()
        got = PhotonTree.in_place(mine_pos, mine_dp, size=size)
        assert got.position is mine_pos and got.dir_pow is mine_dp          # reordered, not copied
        for name in ("position", "dir_pow") + PhotonTree.TABLES:
            assert same_bits(getattr(got, name), getattr(ref, name)), name
    with pytest.raises(ValueError, match="float64 points"):
        PhotonTree.in_place(pos[:10], dp[:10])                              # float32 points: refused


def test_a_shard_gathered_from_setup_chunks_equals_the_one_cut_from_the_whole_map(photons):
    pos, dp = photons
    plan, order = split_plan(pos, 3)
    chunks = [{"position": pos[a:a + 7000], "direction": dp[a:a + 7000, :3], "power": dp[a:a + 7000, 3:]}
              for a in range(0, len(pos), 7000)]
    for s in range(3):
        a, b = plan.photon_range(s)
        cut = PhotonShard(plan, s, pos[order[a:b]].astype(np.float64), dp[order[a:b]])
        got = PhotonShard.gather(plan, s, order, iter(chunks))
        for c in cut.cells:
            assert same_bits(cut.cells[c][1].position, got.cells[c][1].position)
            assert same_bits(cut.cells[c][1].dir_pow, got.cells[c][1].dir_pow)


class OneAtATime:
    """Setup chunks as the cluster's fan-out hands them to a streaming ``finish_setup``
    (distribution/fanout.py ``SetupResults``): each made afresh when read, nothing kept; counts
    how many it has handed out are alive at most at any read, and the reads."""

    def __init__(self, chunks):
        self.chunks, self.alive, self.most, self.reads = chunks, 0, 0, 0

    def __len__(self):
        return len(self.chunks)

    def __getitem__(self, i):
        ch = {f: np.array(a) for f, a in self.chunks[i].items()}   # fresh copies, like a decode
        self.alive += 1
        self.most = max(self.most, self.alive)
        self.reads += 1
        weakref.finalize(ch["position"], self._gone)
        return ch

    def _gone(self):
        self.alive -= 1


def test_a_shard_built_from_chunks_read_one_at_a_time_holds_at_most_two_and_gives_the_same_bits(photons, queries):
    pos, dp = photons
    q, nrm = queries
    chunks = [{"position": pos[a:a + 4000], "direction": dp[a:a + 4000, :3], "power": dp[a:a + 4000, 3:]}
              for a in range(0, len(pos), 4000)]
    whole = ShardedPhotonMap.in_process(pos, dp[:, :3], dp[:, 3:], 3)
    ref = PhotonMap(pos, dp[:, :3], dp[:, 3:]).flux_density(q, nrm, 40, 0.1)
    for s in range(3):
        src = OneAtATime(chunks)
        sm = Sharding(3, s, peer=lambda plan, j: whole.sharded.shards[j]).build(src)
        # read twice (positions, then this shard's photons); never more than the one being read
        # and the one before it, against the 10 chunks a list would hold
        assert src.reads == 2 * len(chunks) and src.most <= 2
        own = sm.sharded.shards[s]
        for c, (_, t) in whole.sharded.shards[s].cells.items():
            assert same_bits(own.cells[c][1].position, t.position) and same_bits(own.cells[c][1].dir_pow, t.dir_pow)
        assert same_bits(sm.flux_density(q, nrm, 40, 0.1), ref)


# --- the exact sharded search ------------------------------------------------------------------

@pytest.mark.parametrize("shards", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("k, radius", [(1, 0.5), (30, 0.05), (200, 0.2), (50, 10.0)])
def test_sharded_estimate_is_the_unsharded_one_bit_for_bit(photons, queries, shards, k, radius):
    pos, dp = photons
    q, nrm = queries
    whole = PhotonMap(pos, dp[:, :3], dp[:, 3:])
    sm = ShardedPhotonMap.in_process(pos, dp[:, :3], dp[:, 3:], shards)
    for filt in ("box", "cone", "epanechnikov"):
        a, fa = whole.flux_density(q, nrm, k, radius, filt, counts=True)
        b, fb = sm.flux_density(q, nrm, k, radius, filt, counts=True)
        assert same_bits(fa, fb) and same_bits(a, b), (filt, int((a != b).any(axis=1).sum()))
    assert np.abs(a).max() > 0 or k == 1
    if shards > 1 and radius < 1:
        assert sm.sharded.hops > sm.sharded.queries   # some queries did cross a cell edge to another shard


@pytest.mark.parametrize("shards", [2, 3])
def test_sharded_distances_and_probes_are_the_unsharded_ones(photons, queries, shards):
    pos, dp = photons
    q, _ = queries
    whole = PhotonMap(pos, dp[:, :3], dp[:, 3:])
    sm = ShardedPhotonMap.in_process(pos, dp[:, :3], dp[:, 3:], shards)
    assert same_bits(whole.tree.kth_distance(q, 12, True)[0], sm.sharded.kth_distance(q, 12, True)[0])
    assert same_bits(whole.probe_distances(20), sm.probe_distances(20))
    for x, y in zip(whole.probe_density(20, 0.05), sm.probe_density(20, 0.05)):
        assert same_bits(x, y)


def test_coincident_photons_tie_exactly_as_unsharded():
    # 300 photons on 3 points: every distance ties; the heap must keep the same ones in the same order.
    pos = np.repeat(np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], dtype=np.float32), 100, axis=0)
    dp = np.tile(np.array([0, -1, 0, 1, 1, 1], dtype=np.float32), (300, 1))
    dp[:, 3] = np.arange(300, dtype=np.float32)       # each photon's power tells which one counted
    whole = PhotonMap(pos, dp[:, :3], dp[:, 3:])
    q, n = np.array([[0.004, 0.001, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    for shards in (2, 3, 4):
        sm = ShardedPhotonMap.in_process(pos, dp[:, :3], dp[:, 3:], shards)
        assert same_bits(whole.flux_density(q, n, 150, 1.0, "cone"), sm.flux_density(q, n, 150, 1.0, "cone"))


def test_a_bad_search_state_is_named_before_any_kernel(photons):
    pos, dp = photons
    plan, _ = split_plan(pos, 2)
    heap, walk = Heap.empty(4, 10), Walk.start(4, plan.levels)
    walk.cell[:] = 0
    a = state_arrays(np.zeros((4, 3)), heap, walk)
    assert state_problems(a, 10, plan, 0) == []
    assert state_problems(state_arrays(np.zeros((4, 3)), None, walk), 10, plan, 0) == []   # a first visit
    assert "missing" in state_problems(state_arrays(None, None, walk), 10, plan, None)[0]  # a reply needs the heap
    assert state_problems(state_arrays(None, heap, walk), 10, plan, None) == []
    assert any(p.startswith("wcell") for p in state_problems(a, 10, plan, 1))   # shard 0's cell sent to 1
    bad = dict(a, hslot=np.full((4, 10), 10, dtype=np.int64))
    assert any(p.startswith("hslot") for p in state_problems(bad, 10, plan, 0))
    bad = dict(a, wnode=np.full((4, plan.levels + 1), 99, dtype=np.int64))
    assert any(p.startswith("wnode") for p in state_problems(bad, 10, plan, 0))
    bad = dict(a, payload=np.zeros((4, 10, 6)))
    assert any(p.startswith("payload") for p in state_problems(bad, 10, plan, 0))
    assert state_problems(a, 0, plan, 0)[0].startswith("k:")


# --- the op: a real map, a real render ----------------------------------------------------------

def small_scene(size: int) -> Scene:
    desc = load_scene_file(CORNELL)
    desc.camera.width = desc.camera.height = size
    return Scene(desc, source=str(CORNELL))


def camera_hits(sc) -> RequestBundle:
    cam = sc.camera
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    o, d = cam.generate_rays(xs.ravel() + 0.5, ys.ravel() + 0.5)
    h = sc.tracer.intersect(o, d)
    i = np.nonzero(h.hit & (sc.materials.kind[np.maximum(h.material, 0)] == 0))[0]
    nrm = np.where((np.einsum("ij,ij->i", h.ng[i], d[i]) < 0)[:, None], h.ng[i], -h.ng[i])
    return RequestBundle(h.position[i], nrm, -d[i], h.material[i], np.arange(len(i), dtype=np.uint64))


@pytest.mark.parametrize("radius", [0.2, {"photons": 2.0}])
def test_a_sharded_photonmap_op_answers_as_the_unsharded_one(radius):
    sc = small_scene(32)
    kw = dict(map="global", photons=30_000, chunk_size=10_000, k=40, max_radius=radius)
    plain = PhotonMapOp(sc, dict(kw), [], NodeContext(name="global"))
    plain.setup()
    req = camera_hits(sc)
    want = plain.compute(req)
    for shards in (2, 3):
        op = PhotonMapOp(sc, dict(kw), [], NodeContext(name="global"))
        op.use_shards(Sharding(shards))
        op.setup()
        assert isinstance(op.map, ShardedPhotonMap)
        assert op.max_radius == plain.max_radius and op.stats == plain.stats
        assert same_bits(op.compute(req), want)
    assert np.abs(want).max() > 0


def test_precompute_is_refused_for_a_sharded_op():
    op = PhotonMapOp(small_scene(8), {"precompute": True}, [], NodeContext(name="g"))
    with pytest.raises(ValueError, match="precompute"):
        op.use_shards(Sharding(2))


def render(doc: dict, sc: Scene, shards: int | None = None) -> np.ndarray:
    net = build_network(parse_manifest(doc, source="t"), sc, seed=1)
    if shards:
        net.nodes["gm"].use_shards(Sharding(shards))
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=2, seed=1, tile_size=8, threads=2)).render().image
    net.close()
    return img


def test_an_image_rendered_with_in_process_shards_is_bit_identical():
    sc = small_scene(20)
    doc = {"network": "pg", "output": "sum", "nodes": {
        "direct": {"op": "direct"},
        "gm": {"op": "photonmap", "params": {"map": "global", "exclude_direct": True, "photons": 20_000,
                                              "chunk_size": 5000, "k": 30, "max_radius": {"scene": 0.05}}},
        "sum": {"op": "combine", "inputs": ["direct", "gm"]}}}
    ref = render(doc, sc)
    for shards in (2, 3):
        assert same_bits(render(doc, sc, shards), ref)
    assert ref.mean() > 0


# --- the manifest field ------------------------------------------------------------------------

def _doc(**gm) -> dict:
    return {"network": "t", "output": "gm", "nodes": {
        "gm": {"op": "photonmap", "params": {"photons": 1000}, **gm}}}


def _problems(doc: dict) -> str:
    with pytest.raises(ValidationError) as e:
        parse_manifest(doc, source="t")
    return "\n".join(e.value.problems)


@pytest.mark.parametrize("bad", [0, -1, 65, 2.5, "2", True])
def test_shards_must_be_an_integer_from_1_to_64(bad):
    msg = _problems(_doc(shards=bad, placement="cluster"))
    assert "nodes.gm.shards" in msg and "1 to 64" in msg


def test_only_a_photonmap_is_sharded_and_not_with_precompute_or_in_a_group():
    doc = {"network": "t", "output": "d", "nodes": {"d": {"op": "direct", "placement": "cluster", "shards": 2}}}
    assert "nodes.d.shards: only a photonmap node is sharded" in _problems(doc)
    msg = _problems(_doc(shards=2, placement="cluster", params={"precompute": True}))
    assert "nodes.gm.shards" in msg and "precompute" in msg
    msg = _problems(_doc(shards=2, placement="cluster", group="g"))
    assert "nodes.gm.shards" in msg and "group" in msg
    msg = _problems(_doc(shards=16, replicas=17, placement="cluster"))
    assert "nodes.gm.shards" in msg and "17 x 16" in msg


def test_replicas_count_every_shard_replica_and_slot_i_holds_shard_i_mod_k():
    spec = parse_manifest(_doc(shards=3, replicas=2, placement="cluster"), source="t").nodes["gm"]
    assert (spec.shards, spec.replicas) == (3, 6)
    assert [spec.shard_of(i) for i in range(6)] == [0, 1, 2, 0, 1, 2]
    assert parse_manifest(_doc(), source="t").nodes["gm"].shards == 1


def test_shards_off_the_cluster_warn_and_render_unsharded(caplog):
    with caplog.at_level(logging.WARNING, logger="lightnet.network"):
        m = parse_manifest(_doc(shards=2), source="t")
    assert "nodes.gm.shards" in caplog.text and "placement: cluster" in caplog.text
    net = build_network(m, small_scene(8))
    net.setup()
    assert isinstance(net.nodes["gm"].map, PhotonMap)   # embedded: the whole map, unsharded
    net.close()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lightnet.network"):
        parse_manifest(copy.deepcopy(_doc(shards=2, placement="cluster")), source="t")
    assert "shards" not in caplog.text
