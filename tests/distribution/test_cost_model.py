"""The cost model (issue 25, item 1): what hosts measure per node, on a real redis-server with real
lightop workers (the ``pool`` fixture) and a real coordinator; the parser that reads it stays strict."""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import numpy as np
import pytest

from lightnet.cluster import cost_model
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.stats import SECONDS_FIELDS, STAT_FIELDS, parse_stats
from lightnet.cpuclock import counted, thread_cpu
from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.options import ClusterOptions
from lightnet.jobs.runner import JobRunner
from lightnet.jobs.store import JobStore
from lightnet.lighting.bundle import RequestBundle
from lightnet.network.builder import node_reads
from lightnet.scene import load_scene

from helpers.cluster import FAST, manifest, settings
from helpers.coordinator import Coordinator
from helpers.jobs import wait_job
from helpers.scene_docs import CORNELL, scene_file

C = {"placement": "cluster"}
# A photon map (setup: shooting 5 chunks over its 2 replicas) asked straight by the renderer: its
# requests travel inline (no blob), so their bytes follow from the request count and the wire layout.
PM = {"pm": {"op": "photonmap", **C, "replicas": 2,
             "params": {"map": "global", "photons": 20000, "chunk_size": 4000, "k": 20}}}


# -- the parser ------------------------------------------------------------------------------------

GOOD = {"requests": 10, "bundles": 2, "in_flight": 0, "bytes_in": 300, "bytes_out": 120, "wire_in": 500,
        "wire_out": 260, "memory_bytes": 4096, "compute_seconds": 0.5, "cpu_seconds": 0.25,
        "setup_seconds": 1, "setup_cpu_seconds": 0.75, "worker": "w", "at": 1.0}


def test_parse_stats_takes_counters_and_seconds():
    got = parse_stats(json.dumps(GOOD).encode())
    assert got == {**{k: GOOD[k] for k in STAT_FIELDS}, **{k: float(GOOD[k]) for k in SECONDS_FIELDS}}
    assert isinstance(got["setup_seconds"], float) and isinstance(got["requests"], int)
    # an older worker's entry (three counters) still parses: the rest are 0
    old = parse_stats(b'{"requests": 3, "bundles": 1, "in_flight": 0}')
    assert old["requests"] == 3 and old["cpu_seconds"] == 0.0 and old["bytes_in"] == 0


@pytest.mark.parametrize("field,value", [
    ("requests", -1), ("bytes_in", 1.5), ("bytes_out", "12"), ("memory_bytes", True), ("wire_in", None),
    ("cpu_seconds", -0.001), ("cpu_seconds", "0.1"), ("setup_seconds", False), ("compute_seconds", [1]),
])
def test_parse_stats_rejects_bad_numbers(field, value):
    assert parse_stats(json.dumps({**GOOD, field: value}).encode()) is None


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
@pytest.mark.parametrize("field", ["cpu_seconds", "setup_cpu_seconds", "bytes_in"])
def test_parse_stats_rejects_non_finite(field, token):
    raw = json.dumps({**GOOD, field: 0}).replace(f'"{field}": 0', f'"{field}": {token}')
    assert token in raw and parse_stats(raw.encode()) is None


def test_the_stored_model_refuses_what_is_not_one(redis_server):
    r = redis_server.client()
    key = cost_model.keys.cost_model("s" * 8, "n" * 8)
    r.set(key, json.dumps({"a": {**cost_model.NodeCost(requests=4, cpu_s=2.0).as_dict()},
                           "b": {**cost_model.NodeCost().as_dict(), "cpu_s": -1},
                           "c": {**cost_model.NodeCost().as_dict(), "requests": "4"}}))
    got = cost_model.load(r, "s" * 8, "n" * 8)
    assert set(got) == {"a"} and got["a"].requests == 4 and got["a"].source == "stored"
    r.set(key, b"not json")
    assert cost_model.load(r, "s" * 8, "n" * 8) == {}
    r.delete(key)


# -- the clock -------------------------------------------------------------------------------------

def _spin(seconds: float) -> float:
    t = time.thread_time()
    x = 0
    while time.thread_time() - t < seconds:
        x += 1
    return time.thread_time() - t


def test_pool_tasks_are_charged_to_the_asking_thread():
    with ThreadPoolExecutor(2) as pool:
        c0 = thread_cpu()
        spent = sum(pool.map(counted(_spin), [0.05, 0.05]))
        charged = thread_cpu() - c0
    # the two tasks ran on other threads; their CPU is on this one's clock (and not much besides)
    assert spent >= 0.1
    assert spent <= charged <= spent + 0.05
    with ThreadPoolExecutor(1) as pool:   # without counted: not charged
        c0 = thread_cpu()
        pool.submit(_spin, 0.05).result()
        assert thread_cpu() - c0 < 0.04


# -- a frame on the cluster -------------------------------------------------------------------------

def _wire_bytes_per_request(m, scene, names=("pm",)) -> tuple[int, int]:
    """(bytes per request, bytes per bundle) of a request's arrays on the wire for the nodes ``names``:
    the fields they read in RequestBundle.WIRE, sample ids as a u4 delta over one u8 base per bundle
    and materials as u2 (codec.wire_request_arrays; they fit on a small scene)."""
    per_row, per_bundle = 0, 0
    for f in node_reads(m, list(names), scene):
        cols = {"position": 3, "normal": 3, "wo": 3, "uv": 2}.get(f, 1)
        if f == "sample_id":
            per_row, per_bundle = per_row + 4, per_bundle + 8
        elif f == "material":
            per_row += 2
        else:
            per_row += np.dtype(RequestBundle.WIRE[f]).itemsize * cols
    return per_row, per_bundle


def _frame_stats(redis_server, sp, m, fields: set[str], **opts) -> dict:
    """One 2-spp frame of ``m`` on the pool, and its session's stats hash once each of ``fields``
    reported after it (read before the session ends: its keys go with it)."""
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**{**FAST, **opts}))
    s = coord.open(sp, m, settings(spp=2))
    try:
        s.wait_ready()
        s.render_frame()
        return _fresh_stats(redis_server.client(), s.sid, fields, time.time())
    finally:
        s.close()


def _fresh_stats(r, sid: str, fields: set[str], since: float, timeout: float = 5.0) -> dict:
    """The session's stats hash once every one of ``fields`` was written after ``since``."""
    deadline = time.monotonic() + timeout
    while True:
        raw = {k.decode(): v for k, v in r.hgetall(SessionKeys(sid).stats).items()}
        fresh = {k for k, v in raw.items() if json.loads(v).get("at", 0) >= since}
        if fields <= fresh or time.monotonic() > deadline:
            return raw
        time.sleep(0.05)


def test_a_frame_leaves_a_measured_cost(pool, redis_server, tmp_path):
    m = manifest("costpm", PM, "pm")
    sp = scene_file(tmp_path, 24)
    scene = load_scene(sp)
    # bundles of at most 256 requests: several of them, so the per-bundle bytes count too
    raw = _frame_stats(redis_server, sp, m, {"pm:0", "pm:1"}, max_requests=256)
    costs = cost_model.node_costs(raw, m)
    c = costs["pm"]
    w, h = scene.camera.width, scene.camera.height
    assert c.replicas == 2
    assert 0 < c.requests <= w * h * 2         # at most one request per camera sample (those that hit)
    assert c.bundles >= c.requests / 256 and c.bundles >= 2
    assert c.cpu_s > 0 and c.cpu_s_per_request > 0
    assert math.isclose(c.cpu_s_per_request, c.cpu_s / c.requests, rel_tol=1e-6)
    per_row, per_bundle = _wire_bytes_per_request(m, scene)
    assert per_row > 0
    assert c.bytes_in == c.requests * per_row + c.bundles * per_bundle   # exactly the codec's sizes
    assert c.bytes_out == c.requests * 3 * 4                            # float32 radiance, 3 per request
    assert math.isclose(c.bytes_out_per_request, 12.0)
    # whole messages: the arrays plus a header and framing of at most a kilobyte a bundle
    assert c.bytes_in < c.wire_in <= c.bytes_in + 1024 * c.bundles
    assert c.bytes_out < c.wire_out <= c.bytes_out + 1024 * c.bundles
    # setup: 5 shooting chunks shared by the replicas, measured on each
    assert c.setup_s > 0 and c.setup_cpu_s > 0
    assert c.memory_bytes >= 0
    per = [parse_stats(raw[f]) for f in ("pm:0", "pm:1")]
    assert all(p["setup_seconds"] > 0 for p in per)
    assert sum(p["requests"] for p in per) == c.requests


# -- a job: its record, GET /v1/jobs/{id}, the stored model ----------------------------------------

def test_a_job_shows_each_nodes_cost_and_keeps_the_model(pool, redis_server, tmp_path):
    doc = {"network": "costjob", "output": "sum",
           "nodes": {"pm": PM["pm"], "direct": {"op": "direct", "params": {"samples": 1}},
                     "sum": {"op": "combine", "inputs": ["direct", "pm"], "params": {"weights": [1.0, 1.0]}}}}
    r = redis_server.client()
    with Coordinator(redis_server.url, tmp_path) as co, co.client() as http:
        res = http.post("/v1/scenes", content=CORNELL.read_bytes(), headers={"Content-Type": "application/yaml"})
        assert res.status_code == 201, res.text
        scene = res.json()["id"]
        res = http.post("/v1/jobs", json={"scene": scene, "network": doc, "spp": 1, "width": 24, "height": 24,
                                          "tile_size": 12})
        assert res.status_code == 202, res.text
        job = wait_job(http, res.json()["id"], timeout=240)
        assert job["state"] == "done", job
        got = http.get(f"/v1/jobs/{job['id']}").json()
        nodes = {n["name"]: n for n in got["nodes"]}
        cost = nodes["pm"]["cost"]
        assert cost is not None and cost["source"] == "measured"
        assert cost["requests"] == nodes["pm"]["requests"] > 0
        assert cost["cpu_s_per_request"] > 0 and cost["setup_s"] > 0 and cost["replicas"] == 2
        assert cost["bytes_out"] == 12 * cost["requests"]
        assert nodes["direct"]["cost"] is None and nodes["sum"]["cost"] is None   # local nodes: not measured
        # the record holds it, and the model of (scene, network) was kept for the next job
        rec = json.loads(r.hget(f"ln:{{jobs}}:job:{job['id']}", "cost"))
        assert rec["pm"] == cost
        spec = json.loads(r.hget(f"ln:{{jobs}}:job:{job['id']}", "spec"))   # its scene: the resized one
        key = (spec["scene"], cost_model.network_digest(spec["manifest"], spec["placement"]))
        stored = cost_model.load(r, *key)
        assert stored["pm"].as_dict() == {**cost, "source": "stored"}
        assert 0 < r.ttl(cost_model.keys.cost_model(*key)) <= cost_model.COST_TTL_S

    # a later job on the same scene and network starts from the stored model: what the runner puts
    # in a record at its start, before its own frame measured anything
    st = JobStore(r)
    r.hdel(f"ln:{{jobs}}:job:{job['id']}", "cost")
    JobRunner._stored_cost(SimpleNamespace(r=r, store=st), job["id"], st.spec(st.raw(job["id"])))
    again = {n["name"]: n["cost"] for n in st.get(job["id"])["nodes"]}
    assert again["pm"] == {**cost, "source": "stored"} and again["direct"] is None
    # a record's cost written by someone else (Redis is writable): an entry that is not one is left out
    r.hset(f"ln:{{jobs}}:job:{job['id']}", "cost", json.dumps({"pm": {**cost, "cpu_s": -1.0}}))
    assert {n["name"]: n["cost"] for n in st.get(job["id"])["nodes"]}["pm"] is None
    r.hset(f"ln:{{jobs}}:job:{job['id']}", "cost", "[1, 2]")
    assert {n["name"]: n["cost"] for n in st.get(job["id"])["nodes"]}["pm"] is None


def test_requests_in_a_shared_blob_count_the_blobs_bytes(pool, redis_server, tmp_path):
    # a combine in the renderer asks two cluster nodes the same bundle: stored once as a blob, each
    # request message only names it; each node's bytes in are still the blob's arrays, exactly
    m = manifest("costblob", {"direct": {"op": "direct", **C}, "pm": {**PM["pm"], "replicas": 1},
                              "sum": {"op": "combine", "inputs": ["direct", "pm"]}}, "sum")
    sp = scene_file(tmp_path, 24)
    raw = _frame_stats(redis_server, sp, m, {"direct:0", "pm:0"}, max_requests=256)
    costs = cost_model.node_costs(raw, m)
    per_row, per_bundle = _wire_bytes_per_request(m, load_scene(sp), ("direct", "pm"))   # the union
    for name in ("direct", "pm"):
        c = costs[name]
        assert c.requests > 0 and c.bundles >= 2 and c.cpu_s > 0
        assert c.bytes_in == c.requests * per_row + c.bundles * per_bundle, name
        assert c.bytes_out == 12 * c.requests
        assert c.wire_in > c.bytes_in
    assert costs["direct"].requests == costs["pm"].requests


# -- autoscaling on the work waiting, in CPU seconds (issue 25, item 4) ---------------------------

def test_pending_cpu_seconds_follow_the_queue_and_the_measured_cost(redis_server, tmp_path):
    from lightnet.cluster import session
    from lightnet.cluster.stats import ClusterSampler
    from lightnet.jobs.store import JobStore as Store
    from lightnet_coordinator.metrics import Metrics
    from prometheus_client import generate_latest

    r = redis_server.client()
    m = manifest("costq", {"pt": {"op": "pathtrace", **C, "replicas": 2}}, "pt")
    sid = session.new_session_id("costq")
    rec = session.make_record(sid, m, "0" * 64, settings(spp=1), ClusterOptions())
    session.publish(r, rec, m, 60_000)
    k = SessionKeys(sid)
    try:
        # 5 bundles answered for 0.5 CPU seconds (0.1 each) by the two replicas; the mux service's
        # entry counts them again and is left out
        r.hset(k.stats, mapping={
            "pt:0": json.dumps({"requests": 300, "bundles": 3, "in_flight": 0, "cpu_seconds": 0.3}),
            "pt:1": json.dumps({"requests": 200, "bundles": 2, "in_flight": 0, "cpu_seconds": 0.2}),
            "pt:mux": json.dumps({"requests": 500, "bundles": 5, "in_flight": 0, "cpu_seconds": 9.0})})

        def node() -> dict:
            snap = ClusterSampler(r, min_interval=0).snapshot()
            return next(s for s in snap["sessions"] if s["session"] == sid)["nodes"][0]
        assert node()["stream_length"] == 0 and node()["pending_cpu_seconds"] == 0
        for _ in range(4):
            r.xadd(k.replica("pt", 0), {"b": b"x"})
        for _ in range(3):
            r.xadd(k.shared("pt"), {"b": b"x"})
        n = node()
        assert n["stream_length"] == 7 and n["cpu_seconds"] == pytest.approx(0.5)
        assert n["pending_cpu_seconds"] == pytest.approx(7 * 0.1)
        # the coordinator's /metrics gauge, which the KEDA trigger reads
        text = generate_latest(Metrics(ClusterSampler(r, min_interval=0), Store(r)).registry).decode()
        line = next(x for x in text.splitlines() if x.startswith('lightnet_node_pending_cpu_seconds{node="pt"}'))
        assert float(line.split()[-1]) == pytest.approx(0.7)
    finally:
        session.end(r, sid)


def test_the_chart_scales_workers_on_pending_cpu_seconds():
    import subprocess
    from pathlib import Path

    import yaml

    helm = Path.home() / ".cache" / "lightnet-tools" / "bin" / "helm"
    if not helm.is_file():
        pytest.skip("helm not installed (scripts/ci-helm.sh builds it); tests/deploy checks the chart too")
    chart = Path(__file__).resolve().parents[2] / "helm" / "lightnet"

    def scaled(*sets: str) -> dict:   # --set-json: a float from --set would be a string
        args = [str(helm), "template", "t", str(chart), "--set", "autoscaling.keda.enabled=true"]
        for s in sets:
            args += ["--set-json", s]
        out = subprocess.run(args, capture_output=True, text=True, timeout=120, check=True).stdout
        return {d["metadata"]["name"]: d for d in yaml.safe_load_all(out) if d and d["kind"] == "ScaledObject"}
    for role in ("lightop", "mux"):
        so = scaled("autoscaling.keda.cpuSecondsPerReplica=1.5")[f"t-lightnet-{role}"]
        trig = {t["name"]: t for t in so["spec"]["triggers"]}
        cpu = trig["pending-cpu-seconds"]
        assert cpu["type"] == "prometheus" and cpu["metadata"]["threshold"] == "1.5"
        assert "lightnet_node_pending_cpu_seconds" in cpu["metadata"]["query"]
    # the renderer scales on jobs, not on this; and the trigger goes with its value
    assert "pending-cpu-seconds" not in {t["name"] for t in scaled()["t-lightnet-renderer"]["spec"]["triggers"]}
    assert "pending-cpu-seconds" not in {t["name"] for t in scaled("autoscaling.keda.cpuSecondsPerReplica=null")[
        "t-lightnet-lightop"]["spec"]["triggers"]}
