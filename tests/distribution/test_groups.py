"""Collocation groups (issue 19, item 1): the nodes of a ``group`` share one worker per replica, so
calls between them are in-process; only the entry nodes are reached through Redis. The images do
not change, and a group whose worker is killed mid-frame is taken over whole by a spare."""

from __future__ import annotations

import copy
import json
import time

import pytest

from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.options import ClusterOptions
from lightnet.distribution.placement import ClusterPlacement, Counted, Unused, slot_key, streamed_nodes
from lightnet.errors import ValidationError
from lightnet.network import load_manifest, parse_manifest
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import wait_until
from lightnet.cluster.session import cluster_slots

from helpers.cluster import FAST, cluster, embedded, left_behind, max_rel_diff, serving, settings
from helpers.kill9 import KillWhileHolding
from helpers.scene_docs import scene_file

LIGHTING = ["direct", "caustics", "global", "gather", "indirect"]   # gi's nodes but the output


def grouped_gi(network: str, replicas: int = 1, group: str | None = "lighting", light: bool = True):
    """The gi preset with its lighting nodes on the cluster (in ``group``, unless None), cheap
    photon maps and irradiance cache with ``light`` (a test's frame, not an image to look at)."""
    doc = copy.deepcopy(load_manifest("gi").raw)
    doc["network"] = network
    for n in LIGHTING:
        doc["nodes"][n].update(placement="cluster", replicas=replicas)
        if group:
            doc["nodes"][n]["group"] = group
    if light:
        doc["nodes"]["global"]["params"].update(photons=8000, chunk_size=4000)
        doc["nodes"]["caustics"]["params"].update(photons=4000)
        doc["nodes"]["indirect"]["params"].update(M=4, N=8)
    return parse_manifest(doc, source=network)


def _problems(doc: dict) -> list[str]:
    with pytest.raises(ValidationError) as e:
        parse_manifest(doc, source="t")
    return e.value.problems


def _doc(**nodes) -> dict:
    return {"network": "t", "output": "sum", "nodes": {
        "a": {"op": "direct", **nodes.get("a", {})},
        "b": {"op": "direct", **nodes.get("b", {})},
        "sum": {"op": "combine", "inputs": ["a", "b"], **nodes.get("sum", {})}}}


# --- the manifest -----------------------------------------------------------------------------

def test_a_group_takes_only_cluster_nodes_and_names_the_field():
    msg = "\n".join(_problems(_doc(a={"group": "g"}, b={"group": "g", "placement": "cluster"})))
    assert "nodes.a.group" in msg and "placement: cluster" in msg
    assert "nodes.b.group" not in msg


def test_a_groups_nodes_share_their_replicas():
    c = {"placement": "cluster", "group": "g"}
    msg = "\n".join(_problems(_doc(a={**c, "replicas": 2}, b={**c, "replicas": 3})))
    assert "nodes.b.replicas" in msg and "group 'g'" in msg and "a has 2" in msg and "b has 3" in msg
    parse_manifest(_doc(a={**c, "replicas": 2}, b={**c, "replicas": 2}), source="t")   # equal: fine


@pytest.mark.parametrize("bad", ["two words", "", 7, ["g"], "x" * 65, "dots.no"])
def test_group_names_are_checked_like_node_names(bad):
    msg = "\n".join(_problems(_doc(a={"placement": "cluster", "group": bad})))
    assert "nodes.a.group" in msg and "letters, digits" in msg


def test_entry_nodes_are_those_asked_from_outside_the_group():
    m = grouped_gi("gi-groups")
    assert m.groups() == {"lighting": ["direct", "caustics", "global", "gather", "indirect"]}
    # total (the renderer's) asks direct, caustics, indirect; global and gather only the group asks
    assert m.group_entries("lighting") == ["direct", "caustics", "indirect"]
    assert [s.name for s in streamed_nodes(m)] == ["direct", "caustics", "indirect"]
    # an AOV frame asks every node from the renderer: then every member is an entry
    assert m.group_entries("lighting", aovs=True) == LIGHTING
    assert [s.name for s in streamed_nodes(m, aovs=True)] == LIGHTING


def test_an_ungrouped_manifest_is_unchanged():
    m = grouped_gi("gi-plain", group=None)
    assert m.groups() == {} and all(s.group is None for s in m.nodes.values())
    assert [s.name for s in streamed_nodes(m)] == LIGHTING
    keys = SessionKeys("s")
    assert slot_key(keys, m.nodes["global"], 0) == keys.slot("global", 0)
    assert set(cluster_slots(m, ClusterOptions())) == set(LIGHTING)


def test_a_group_is_one_slot_per_replica_and_one_watched_entry():
    m = grouped_gi("gi-groups", replicas=2)
    keys = SessionKeys("s")
    assert {slot_key(keys, m.nodes[n], 1) for n in LIGHTING} == {keys.group_slot("lighting", 1)}
    assert keys.group_slot("lighting", 1) != keys.slot("lighting", 1)    # a node may be named like a group
    slots = cluster_slots(m, ClusterOptions())
    assert list(slots) == ["group lighting (direct, caustics, global, gather, indirect)"]
    assert sorted(f"{n}:{i}" for n, i in next(iter(slots.values()))) == sorted(
        f"{n}:{i}" for n in LIGHTING for i in (0, 1))     # every member reports ready, per replica


def test_a_group_worker_builds_members_in_process(tmp_path):
    """The placement alone decides: hosted members are real ops (counted), no proxy at all."""
    from lightnet.scene import load_scene
    m = grouped_gi("gi-groups")
    scene = load_scene(scene_file(tmp_path, 16))
    pl = ClusterPlacement(scene, m, SessionKeys("s"), channel=None, options=ClusterOptions(),
                          hosted=set(LIGHTING), roots=m.group_entries("lighting"))
    net = pl.build(seed=0)
    assert pl.proxies == [] and set(pl.counted) == set(LIGHTING)
    assert all(isinstance(net.nodes[n], Counted) for n in LIGHTING)
    assert isinstance(net.nodes["total"], Unused)                     # the renderer's node
    assert net.nodes["gather"].inner.inputs == [net.nodes[n] for n in ("direct", "caustics", "global")]


# --- a grouped frame on a real Redis ----------------------------------------------------------

def test_a_grouped_gi_frame_equals_embedded_and_sends_nothing_to_internal_members(redis_server,
                                                                                 workers_factory, tmp_path):
    serving(workers_factory, redis_server, "gigroup", ("lightop",))
    m = grouped_gi("gigroup")
    sp = scene_file(tmp_path, 32)
    st = settings(spp=2, threads=2, tile=16)
    ref = embedded(sp, m, st)
    r = redis_server.client()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, m, st)
    try:
        s.wait_ready()
        k = s.keys
        lighting = s.report["lighting"]
        assert sorted(lighting) == sorted(f"{n}:0" for n in LIGHTING)          # every member reported
        assert len({v["worker"] for v in lighting.values()}) == 1              # by one worker
        assert all(v["group"] == "lighting" for v in lighting.values())
        assert sum(v["ran"] for v in lighting.values() if v["tasks"]) >= 2   # the global map's chunks
        assert r.get(k.group_slot("lighting", 0)) is not None
        assert not any(r.exists(k.slot(n, 0)) for n in LIGHTING)               # no per-node slot
        # internal members have no streams: nothing can be sent to them
        assert not r.exists(k.replica("global", 0)) and not r.exists(k.replica("gather", 0))
        assert all(r.exists(k.replica(n, 0)) for n in ("direct", "caustics", "indirect"))
        res = s.render_frame()
        t_end = time.time()

        def fresh():
            got = {f.decode(): json.loads(v) for f, v in r.hgetall(k.stats).items()}
            return got if all(f"{n}:0" in got and got[f"{n}:0"]["at"] >= t_end for n in LIGHTING) else None
        stats = wait_until(fresh, 10, "the group's stats after the frame")
        assert not r.exists(k.replica("global", 0)) and not r.exists(k.replica("gather", 0))
    finally:
        s.close()
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
    assert res.image.mean() > 0
    # the gather's calls stayed in the worker: its members computed, but received no bundle
    for n in ("global", "gather"):
        assert stats[f"{n}:0"]["bundles"] == 0 and stats[f"{n}:0"]["requests"] > 0, stats
    for n in ("direct", "indirect"):
        assert stats[f"{n}:0"]["bundles"] > 0, stats
    assert left_behind(r, coord.last_session) == []


def test_grouped_and_ungrouped_give_the_same_image_with_two_replicas(redis_server, workers_factory, tmp_path):
    """Two group replicas: the photon setup fans out per node over both workers, the mux routes
    over the group's slots; the image is the embedded one."""
    serving(workers_factory, redis_server, "gigroup2", ("lightop", "lightop"))
    m = grouped_gi("gigroup2", replicas=2)
    sp = scene_file(tmp_path, 24)
    st = settings(spp=2, threads=2, tile=8)
    ref = embedded(sp, m, st)
    res, coord = cluster(redis_server.url, sp, m, st)
    assert int((res.image != ref).any(axis=2).sum()) == 0
    lighting = coord.last_report["lighting"]
    assert sorted(lighting) == sorted(f"{n}:{i}" for n in LIGHTING for i in (0, 1))
    for i in (0, 1):   # replica i of every member is served by one worker
        assert len({lighting[f"{n}:{i}"]["worker"] for n in LIGHTING}) == 1
    assert lighting["global:0"]["worker"] != lighting["global:1"]["worker"]
    # each photon chunk shot once (round 1; a later round shares the precomputation's slices)
    assert lighting["global:0"]["ran_rounds"][0] + lighting["global:1"]["ran_rounds"][0] == 2


# --- failure ----------------------------------------------------------------------------------

def _pending(r, consumer: str, k: SessionKeys) -> int:
    n = 0
    for node in ("direct", "caustics", "indirect"):
        st = k.replica(node, 0)
        if r.exists(st):
            n += sum(c["pending"] for c in r.xinfo_consumers(st, "g") if c["name"].decode() == consumer)
    return n


def test_kill_9_of_a_group_worker_mid_frame_a_spare_takes_the_group_and_the_image_is_identical(
        redis_server, workers_factory, tmp_path):
    _, procs = serving(workers_factory, redis_server, "gikill", ("lightop", "lightop"))
    m = grouped_gi("gikill")
    sp = scene_file(tmp_path, 40)
    st = settings(spp=4, threads=2, tile=8)
    ref = embedded(sp, m, st)
    r = redis_server.client()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, m, st)
    try:
        s.wait_ready()
        holder = r.get(s.keys.group_slot("lighting", 0)).decode()
        victim = next(p for p in procs if p.name == holder)
        spare = next(p for p in procs if p is not victim)
        killer = KillWhileHolding(victim, lambda: _pending(r, victim.name, s.keys) > 0)
        try:
            res = s.render_frame(killer.progress)
        finally:
            killer.finish()
        new_holder = r.get(s.keys.group_slot("lighting", 0))
    finally:
        s.close()
    assert killer.killed and victim.wait(5) == -9
    assert new_holder is not None and new_holder.decode() == spare.name     # the spare took the group
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ, max rel {max_rel_diff(res.image, ref):.3g}"
    log = spare.log.read_text()
    assert "serving" in log and "reclaimed" in log      # it set the group up and redid the dead one's bundles
