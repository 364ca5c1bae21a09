"""``placement: auto`` (issue 25, item 2): the policy as a pure function (costs + workers ->
placement), the manifest's checks, and real frames on a real redis-server with real lightop
workers (the ``pool`` fixture: 2 workers) whose images equal the embedded render bit for bit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightnet.cluster import auto_placement as ap
from lightnet.cluster.cost_model import NodeCost
from lightnet.errors import ValidationError
from lightnet.network import parse_manifest

from helpers.cluster import cluster, embedded, settings
from helpers.coordinator import Coordinator, embedded as embedded32, exr_from
from helpers.jobs import wait_job
from helpers.scene_docs import scene_file

PM = {"op": "photonmap", "params": {"map": "global", "photons": 4000, "chunk_size": 2000, "k": 20}}
DOC = {"network": "autonet", "output": "sum", "placement": "auto",
       "nodes": {"direct": {"op": "direct", "params": {"samples": 1}}, "pm": PM,
                 "gather": {"op": "combine", "inputs": ["direct", "pm"]},
                 "sum": {"op": "combine", "inputs": ["direct", "gather"], "params": {"weights": [1.0, 0.5]}}}}


def _m(doc=DOC):
    return parse_manifest(json.loads(json.dumps(doc)), source="test")


def _cost(cpu_s: float, requests: int = 1000, setup_cpu_s: float = 0.0, bytes_per_request: float = 40.0,
          bundles: int = 10) -> NodeCost:
    return NodeCost(requests=requests, bundles=bundles, replicas=1, cpu_s=cpu_s, cpu_s_per_request=cpu_s / requests,
                    setup_cpu_s=setup_cpu_s, bytes_in_per_request=bytes_per_request * 0.7,
                    bytes_out_per_request=bytes_per_request * 0.3, bytes_in=int(bytes_per_request * 0.7 * requests),
                    bytes_out=int(bytes_per_request * 0.3 * requests))


# -- the manifest ------------------------------------------------------------------------------------

def test_top_level_auto_places_every_node_without_a_placement_of_its_own():
    doc = json.loads(json.dumps(DOC))
    doc["nodes"]["direct"]["placement"] = "local"
    m = _m(doc)
    assert {n: s.placement for n, s in m.nodes.items()} == {"direct": "local", "pm": "auto", "gather": "auto",
                                                            "sum": "auto"}
    assert ap.auto_nodes(m) == ["pm", "gather", "sum"]
    plain = _m({**DOC, "placement": "local"})
    assert {s.placement for s in plain.nodes.values()} == {"local"}


@pytest.mark.parametrize("doc,field", [
    ({**DOC, "placement": "cluster"}, "placement:"),
    ({**DOC, "placement": 3}, "placement:"),
    ({**DOC, "nodes": {**DOC["nodes"], "pm": {**PM, "placement": "auto", "group": "g"}}}, "nodes.pm.group"),
    ({**DOC, "nodes": {**DOC["nodes"], "pm": {**PM, "placement": "autox"}}}, "nodes.pm.placement"),
])
def test_bad_auto_placements_name_the_field(doc, field):
    with pytest.raises(ValidationError) as e:
        _m(doc)
    assert field in str(e.value)


# -- the policy (pure) -----------------------------------------------------------------------------

def test_default_without_a_model_every_worker_and_cheap_combines_with_their_caller():
    m = _m()
    got = ap.decide(m, {}, 3)
    # direct has two callers (gather, sum): no one place; pm has one (gather) but is no cheap op
    assert got["direct"] == ap.NodePlacement("cluster", 3, None)
    assert got["pm"] == ap.NodePlacement("cluster", 3, None)
    assert got["sum"] == ap.NodePlacement("local")                    # the output: with the renderer
    assert got["gather"] == ap.NodePlacement("local")                 # joins sum, which is local
    assert ap.decide(m, {}, 0)["pm"].replicas == 1                     # no worker yet: counted as one


def test_replicas_follow_the_cpu_share_at_least_one_at_most_the_workers():
    m = _m()
    costs = {"pm": _cost(8.0, bytes_per_request=10), "direct": _cost(2.0, bytes_per_request=10),
             "gather": _cost(1.0, bytes_per_request=10), "sum": _cost(0.01, bytes_per_request=10)}
    got = ap.decide(m, costs, 8)
    assert got["pm"].replicas == 8 and got["direct"].replicas == 2     # ceil(8 x 2 / 8)
    # gather's hops (10 bundles x 0.8 ms + 10 kB x 2.5 ns) cost less than its 1 s: it stays on its own
    assert got["gather"] == ap.NodePlacement("cluster", 1, None)
    assert got["sum"] == ap.NodePlacement("cluster", 1, None)
    assert ap.decide(m, {**costs, "direct": _cost(1e-9, bytes_per_request=10)}, 8)["direct"].replicas == 1
    # setup is CPU that replicas share too: a setup-heavy node gets replicas for a parallel setup
    heavy = ap.decide(m, {**costs, "direct": _cost(0.1, setup_cpu_s=7.9, bytes_per_request=10)}, 8)
    assert heavy["direct"].replicas == 8


def test_a_node_whose_hop_costs_more_than_its_compute_joins_its_caller():
    m = _m()
    # gather: 1 ms of CPU, 10 bundles and 1 MB over Redis (10.5 ms): collocated with sum; sum's hop
    # also costs more than its compute, and its caller is the renderer: both local
    cheap = {"pm": _cost(4.0), "direct": _cost(2.0), "gather": _cost(1e-3, bytes_per_request=1000),
             "sum": _cost(1e-3, bytes_per_request=1000)}
    got = ap.decide(m, cheap, 4)
    assert got["gather"] == got["sum"] == ap.NodePlacement("local")
    # sum expensive (kept on the cluster): gather joins its group, one worker per replica for both
    got = ap.decide(m, {**cheap, "sum": _cost(4.0, bytes_per_request=10)}, 4)
    assert got["gather"] == got["sum"] == ap.NodePlacement("cluster", 4, "auto-sum")
    # measured inside a group (no bundles of its own): it stays there, though its bytes read 0
    inside = {**cheap, "sum": _cost(4.0, bytes_per_request=10), "gather": _cost(1.0, bytes_per_request=0, bundles=0)}
    assert ap.decide(m, inside, 4)["gather"].group == "auto-sum"
    # a setup-heavy node is not set up in the renderer: it stays on the cluster
    setup = {**cheap, "sum": _cost(1e-3, setup_cpu_s=5.0, bytes_per_request=1000)}
    assert ap.decide(m, setup, 4)["sum"].placement == "cluster"


def test_apply_gives_a_concrete_manifest_that_validates():
    m = _m()
    chosen = ap.decide(m, {"pm": _cost(4.0), "direct": _cost(2.0),
                           "gather": _cost(1e-3, bytes_per_request=1000), "sum": _cost(4.0, bytes_per_request=10)}, 4)
    r = ap.apply(m, chosen)
    assert not ap.auto_nodes(r) and "placement" not in r.raw
    assert {n: (s.placement, s.replicas, s.group) for n, s in r.nodes.items()} == {
        "direct": ("cluster", 2, None), "pm": ("cluster", 4, None),
        "gather": ("cluster", 4, "auto-sum"), "sum": ("cluster", 4, "auto-sum")}
    assert r.group_entries("auto-sum") == ["sum"]
    assert ap.resolve(_m({**DOC, "placement": "local"}), {}, 4)[1] == {}


def test_a_sharded_auto_map_keeps_its_shards_and_stays_out_of_groups():
    doc = json.loads(json.dumps(DOC))
    doc["nodes"]["pm"]["shards"] = 2
    m = _m(doc)
    chosen = ap.decide(m, {}, 4)
    assert chosen["pm"] == ap.NodePlacement("cluster", 4, None)
    spec = ap.apply(m, chosen).nodes["pm"]
    assert (spec.shards, spec.replicas, spec.group) == (2, 4, None)   # 2 replicas per shard


def test_the_records_chosen_placement_is_parsed_strictly():
    good = {"pm": {"placement": "cluster", "replicas": 2, "group": None}}
    assert ap.parse_record(json.dumps(good)) == good
    bad = {"a": {"placement": "auto", "replicas": 1, "group": None},
           "b": {"placement": "cluster", "replicas": 0, "group": None},
           "c": {"placement": "cluster", "replicas": True, "group": None},
           "d": {"placement": "local", "replicas": 1, "group": 7}, "e": [1], "f": {"placement": "local"}}
    assert ap.parse_record(json.dumps({**bad, **good})) == good
    assert ap.parse_record("[1]") == {} and ap.parse_record(b"\xff") == {} and ap.parse_record(None) == {}


# -- real frames ------------------------------------------------------------------------------------

def test_auto_embedded_is_the_local_image(tmp_path):
    sp = scene_file(tmp_path, 16)
    st = settings(spp=1)
    assert np.array_equal(embedded(sp, _m(), st), embedded(sp, _m({**DOC, "placement": "local"}), st))


def test_auto_on_the_cluster_renders_the_embedded_image_and_reports_its_placement(pool, redis_server, tmp_path):
    sp = scene_file(tmp_path, 16)
    st = settings(spp=1)
    want = embedded(sp, _m({**DOC, "placement": "local"}), st)
    res, coord = cluster(redis_server.url, sp, _m(), st)
    assert np.array_equal(res.image, want)
    got = coord.last_report["placement"]
    assert got["pm"] == {"placement": "cluster", "replicas": 2, "group": None}   # the pool's 2 workers
    assert got["sum"]["placement"] == "local"


def test_an_auto_job_records_its_placement_and_the_next_follows_the_model(pool, redis_server, tmp_path):
    r = redis_server.client()
    (tmp_path / "s").mkdir()
    sp = scene_file(tmp_path / "s", 16)
    want, _ = embedded32(sp, {**DOC, "placement": "local"}, 1, 3, tile=8)
    with Coordinator(redis_server.url, tmp_path) as co, co.client() as http:
        res = http.post("/v1/scenes", content=sp.read_bytes(), headers={"Content-Type": "application/yaml"})
        assert res.status_code == 201, res.text
        scene = res.json()["id"]
        body = {"scene": scene, "network": DOC, "spp": 1, "seed": 3, "tile_size": 8}
        jobs = []
        for _ in range(2):   # the first: the default; the second: the first's measured model
            res = http.post("/v1/jobs", json=body)
            assert res.status_code == 202, res.text
            job = wait_job(http, res.json()["id"], timeout=240)
            assert job["state"] == "done", job
            jobs.append(http.get(f"/v1/jobs/{job['id']}").json())
        assert json.loads(r.hget(f"ln:{{jobs}}:job:{jobs[0]['id']}", "chosen")) == \
            {n["name"]: n["chosen"] for n in jobs[0]["nodes"]}
        for j in jobs:
            nodes = {n["name"]: n for n in j["nodes"]}
            assert {n["placement"] for n in nodes.values()} == {"auto"}   # the manifest as written
            assert nodes["pm"]["chosen"]["placement"] == "cluster" and nodes["pm"]["chosen"]["replicas"] >= 1
            got, _ = exr_from(http.get(f"/v1/jobs/{j['id']}/image.exr").content, tmp_path)
            assert np.array_equal(got, want)
        first = {n["name"]: n for n in jobs[0]["nodes"]}
        # the first job: the default (no model yet): pm on both workers, the combines in the renderer
        assert first["pm"]["chosen"] == {"placement": "cluster", "replicas": 2, "group": None}
        assert first["sum"]["chosen"] == first["gather"]["chosen"] == {"placement": "local", "replicas": 1,
                                                                        "group": None}
        assert first["pm"]["cost"]["source"] == "measured" and first["pm"]["cost"]["requests"] > 0
        # the second job was placed from the first's model (stored under the auto manifest's digest)
        second = {n["name"]: n["chosen"] for n in jobs[1]["nodes"]}
        measured = {n: NodeCost(**{k: v for k, v in c["cost"].items()}) for n, c in first.items() if c["cost"]}
        assert second == ap.as_record(ap.decide(_m(), measured, 2))


def test_hop_cost_counts_bundles_and_bytes():
    c = _cost(0.01, requests=1000, bytes_per_request=1000, bundles=4)
    assert ap.hop_s(c) == pytest.approx(4 * ap.REDIS_S_PER_BUNDLE + 1e6 * ap.REDIS_S_PER_BYTE)
    assert ap.hop_bound(c) is False                                     # 5.7 ms of hops, 10 ms of CPU
    assert ap.hop_bound(_cost(0.01, requests=1000, bytes_per_request=1000, bundles=20)) is True


def test_a_setup_heavy_input_keeps_its_cheap_caller_on_the_cluster_in_one_group():
    doc = {"network": "pg", "output": "total", "placement": "auto",
           "nodes": {"direct": {"op": "direct"}, "global": PM,
                     "total": {"op": "combine", "inputs": ["direct", "global"]}}}
    m = _m(doc)
    hop = dict(bytes_per_request=42, bundles=50)   # 40 ms of hops each, a few ms of CPU
    costs = {"direct": _cost(0.003, **hop), "total": _cost(0.001, **hop),
             "global": _cost(0.013, setup_cpu_s=2.0, **hop)}
    got = ap.decide(m, costs, 3)
    # without its map, total and direct would run in the renderer; the map would then be set up there
    assert got == {n: ap.NodePlacement("cluster", 3, "auto-total") for n in ("direct", "global", "total")}
    light = ap.decide(m, {**costs, "global": _cost(0.013, setup_cpu_s=0.001, **hop)}, 3)
    assert light == {n: ap.NodePlacement("local") for n in ("direct", "global", "total")}


def test_a_cheap_node_with_several_callers_joins_them_when_they_share_a_group():
    doc = {"network": "mc", "output": "total", "placement": "auto",
           "nodes": {"direct": {"op": "direct"}, "global": PM,
                     "gather": {"op": "combine", "inputs": ["direct", "global"]},
                     "total": {"op": "combine", "inputs": ["direct", "gather"]}}}
    m = _m(doc)
    hop = dict(bytes_per_request=42, bundles=50)
    costs = {"direct": _cost(0.003, **hop), "gather": _cost(0.001, **hop), "total": _cost(0.001, **hop),
             "global": _cost(0.013, setup_cpu_s=2.0, **hop)}
    got = ap.decide(m, costs, 2)
    # global keeps gather, then total, on the cluster; direct's callers (gather, total) are one group
    assert {n: (c.placement, c.group) for n, c in got.items()} == {n: ("cluster", "auto-total") for n in doc["nodes"]}
    # direct expensive: it stays on its own
    alone = ap.decide(m, {**costs, "direct": _cost(5.0, **hop)}, 2)
    assert alone["direct"] == ap.NodePlacement("cluster", 2, None) and alone["gather"].group == "auto-total"
