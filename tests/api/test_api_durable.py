"""Durable jobs: kill -9 the coordinator mid-job, start another: the job finishes, only the tiles not
yet stored are rendered again, and the image equals the embedded render. Jobs start by priority,
then first come; several render at once; four different jobs submitted together all come out right."""

from __future__ import annotations

import pytest

from lightnet.distribution.keys import JOBS_RUNNING, JobKeys
from lightnet.jobs.store import JobSpec, JobStore
from lightnet.jobs.limits import LimitError, Limits
from lightnet.cluster.local import RedisServer, wait_until
from lightnet_coordinator.models import EXAMPLE_SCENE as EXAMPLE

from helpers.cluster import max_rel_diff
from helpers.coordinator import Coordinator, embedded, exr_from, preset, sse
from helpers.jobs import drain, wait_job
from helpers.scene_docs import CAUSTICS, CORNELL, scene_file

FAST_LEASE = {"LIGHTNET_JOB_LEASE_MS": "1000"}


def gated(doc: dict, gate: str, hold_from: int = 0) -> dict:
    """A one-node preset ``doc`` with its op gated (plugin_ops: ``test_gated_<op>``): bundles holding
    a sample id >= ``hold_from`` wait while the Redis key ``gate`` exists; the image is the preset's."""
    (node,) = doc["nodes"].values()
    node["op"] = f"test_gated_{node['op']}"
    node["params"] = {**node.get("params", {}), "gate": gate, "hold_from": hold_from}
    return {**doc, "network": f"gated-{doc['network']}"}


@pytest.mark.parametrize("stop", ["kill9", "stop"], ids=["kill -9", "SIGTERM"])
def test_a_killed_coordinators_job_is_finished_by_the_next_redoing_only_missing_tiles(redis_server, tmp_path, stop):
    data = tmp_path / "data"  # shared by both coordinators, as a volume would be
    r = redis_server.client()
    gate = f"t:{tmp_path.name}:gate"
    r.set(gate, "1", ex=300)
    # samples are keyed pixel * spp + s: the first row of tiles (y < 16, tiles 0-3) renders, the rest
    # waits at the gate, so coord-a cannot finish the frame before it is stopped, however fast it is
    network = gated(preset("pathtrace"), f"{redis_server.url} {gate}", hold_from=16 * 64 * 64)
    a = Coordinator(redis_server.url, tmp_path, env=FAST_LEASE, data_dir=data, name="coord-a",
                    plugin_ops=True).wait_ready()
    b = None
    try:
        with a.client() as http:
            sid = http.post("/v1/scenes", content=CORNELL.read_bytes(),
                            headers={"Content-Type": "application/yaml"}).json()["id"]
            job = http.post("/v1/jobs", json={"scene": sid, "network": network, "spp": 64, "width": 64,
                                              "height": 64, "tile_size": 16, "seed": 11}).json()
            first = sse(http, job["id"], stop=lambda ev: ev[1] == "tile")
        # mid-frame: at least one tile stored, the rest held. kill -9: the lease expires and the job
        # is recovered; SIGTERM (docker restart): the coordinator hands the job back itself. The gate
        # opens only once coord-a is gone (or has let go of the job), so it adds no tile after.
        if stop == "kill9":
            a.kill9()
        else:
            a.terminate()
            store = JobStore(r)
            wait_until(lambda: store.get(job["id"])["state"] == "queued", 60, "coord-a hands the job back",
                       logs=[a.log])
        r.delete(gate)
        a.stop()
        b = Coordinator(redis_server.url, tmp_path, env=FAST_LEASE, data_dir=data, name="coord-b",
                        plugin_ops=True).wait_ready()
        with b.client() as http:
            done = wait_job(http, job["id"], timeout=600)
            assert done["state"] == "done", done
            events = sse(http, job["id"])
            tiles = [d for _, k, d in events if k == "tile"]
            by_a = {t["index"] for t in tiles if t["coordinator"] == "coord-a"}
            by_b = [t["index"] for t in tiles if t["coordinator"] == "coord-b"]
            assert first[-1][2]["index"] in by_a
            assert len(by_a) < 16, "the kill came before the frame was done"
            assert by_a <= {0, 1, 2, 3}, "coord-a rendered no tile past the gate"
            assert sorted(by_a | set(by_b)) == list(range(16)) and not by_a & set(by_b) and len(by_b) == len(set(by_b))
            att = done["attempts"]
            assert [x["coordinator"] for x in att] == ["coord-a", "coord-b"]
            assert att[0]["tiles_todo"] == 16 and att[1]["tiles_todo"] == 16 - len(by_a)
            states = [d["state"] for _, k, d in events if k == "state"]
            assert states.count("queued") == 2 and states[-1] == "done"  # queued again (lease expired or handed back)
            got, _ = exr_from(http.get(f"/v1/jobs/{job['id']}/image.exr").content, tmp_path)
        want, _ = embedded(scene_file(tmp_path, 64), preset("pathtrace"), 64, 11, tile=16)
        assert max_rel_diff(got, want) <= 1e-5
    finally:
        a.stop()
        if b is not None:
            b.stop()


def test_a_coordinator_that_lost_its_lease_cannot_take_the_job_from_its_successor(redis_server):
    """A stalls past its lease, B takes the job over, A then lets go of it: the job must stay B's,
    and when B dies too it must be queued again (not left 'rendering' outside every set)."""
    r = redis_server.client()
    store = JobStore(r)
    drain(store)
    jid = store.create(JobSpec(scene="0" * 64, network="direct", manifest=preset("direct")), Limits())
    assert store.claim("coord-a", 60000) == jid
    assert store.set_state(jid, "rendering", owner="coord-a") == 1
    lease = JobKeys(jid).lease
    r.delete(lease)                                      # A's lease expired while it stalled
    assert store.recover() == [jid]                      # queued again
    assert store.claim("coord-b", 60000) == jid
    assert store.set_state(jid, "rendering", owner="coord-b") == 1
    assert store.set_state(jid, "failed", owner="coord-a", reason="late") == -2   # A: lease lost
    store.release(jid, "coord-a")                        # A lets go (its failure path)
    assert r.get(lease) == b"coord-b" and r.sismember(JOBS_RUNNING, jid)
    r.delete(lease)                                      # B dies
    assert store.recover() == [jid] and store.get(jid)["state"] == "queued"
    store.cancel(jid)


def test_queue_order_priority_then_first_come(redis_server):
    r = redis_server.client()
    store = JobStore(r)
    drain(store)
    spec = dict(scene="0" * 64, network="direct", manifest=preset("direct"))
    ids = {name: store.create(JobSpec(**spec, priority=p), Limits()) for name, p in
           (("low1", -5), ("mid1", 0), ("high", 50), ("mid2", 0), ("low2", -5))}
    order = [store.claim("tester", 5000) for _ in range(5)]
    assert order == [ids[n] for n in ("high", "mid1", "mid2", "low1", "low2")]
    assert store.claim("tester", 5000) is None
    for jid in order:
        assert r.get(JobKeys(jid).lease) == b"tester"
        store.cancel(jid)
    with pytest.raises(LimitError) as e:
        full = Limits(max_queued_jobs=1)
        store.create(JobSpec(**spec), full)
        store.create(JobSpec(**spec), full)
    assert e.value.limit == "max_queued_jobs"


def test_four_different_jobs_at_once(redis_server, lightop, tmp_path):
    """One coordinator renders two at a time, a second one (same data directory) one more; each job
    is driven by exactly one of them."""
    admin = redis_server.client()
    gate = f"t:{tmp_path.name}:gate"
    admin.set(gate, "1", ex=300)
    held = f"{redis_server.url} {gate}"   # the first two jobs cannot finish before both are rendering
    small_caustics = {"network": "small-caustics", "output": "total", "nodes": {
        "direct": {"op": "direct"},
        "caustic": {"op": "photonmap", "params": {"map": "caustic", "photons": 20000, "k": 20, "max_radius": 0.05}},
        "total": {"op": "combine", "inputs": ["direct", "caustic"]}}}
    with Coordinator(redis_server.url, tmp_path, concurrency=2, data_dir=tmp_path / "data", plugin_ops=True) as c, \
            Coordinator(redis_server.url, tmp_path, concurrency=1, data_dir=tmp_path / "data", plugin_ops=True):
        with c.client() as http:
            up = {}
            for name, path in (("cornell", CORNELL), ("caustics", CAUSTICS)):
                up[name] = http.post("/v1/scenes", content=path.read_bytes(),
                                     headers={"Content-Type": "application/yaml"}).json()["id"]
            jobs = [
                ("cornell", CORNELL, gated(preset("direct"), held), preset("direct"),
                 dict(spp=4, width=48, height=48, placement="cluster")),
                ("cornell", CORNELL, gated(preset("pathtrace"), held), preset("pathtrace"), dict(spp=8, width=40, height=32)),
                ("caustics", CAUSTICS, small_caustics, small_caustics, dict(spp=4, width=48, height=48)),
                ("caustics", CAUSTICS, "direct", preset("direct"), dict(spp=2, width=32, height=48, aovs=True)),
            ]
            ids = []
            for i, (scene, _, net, _, kw) in enumerate(jobs):
                r = http.post("/v1/jobs", json={"scene": up[scene], "network": net, "seed": 20 + i, **kw})
                assert r.status_code == 202, r.text
                ids.append(r.json()["id"])
            # the first two are claimed first, by two drivers (neither can finish while held)
            for jid in ids[:2]:
                wait_job(http, jid, timeout=300, states=("rendering", "failed"))
            admin.delete(gate)
            done = [wait_job(http, jid, timeout=600) for jid in ids]
            assert [d["state"] for d in done] == ["done"] * 4, [(d["state"], d["reason"]) for d in done]
            assert [len(d["attempts"]) for d in done] == [1] * 4
            # two drivers: some two jobs rendered at the same time
            spans = sorted((d["started"], d["finished"]) for d in done)
            assert any(s2 < f1 for (_, f1), (s2, _) in zip(spans, spans[1:])), spans
            assert done[0]["started"] < done[1]["finished"] and done[1]["started"] < done[0]["finished"], spans
            for (scene, path, _, doc, kw), d in zip(jobs, done):
                got, _ = exr_from(http.get(f"/v1/jobs/{d['id']}/image.exr").content, tmp_path)
                want, _ = embedded(scene_file(tmp_path, kw["width"], height=kw["height"], src=path), doc, kw["spp"],
                                   d["seed"], aovs=kw.get("aovs", False))
                assert got.shape == want.shape and max_rel_diff(got, want) <= 1e-5, d["id"]


def test_redis_down_is_503_and_not_ready_then_recovers(tmp_path):
    with RedisServer(tmp_path) as srv, Coordinator(srv.url, tmp_path) as c:
        with c.client() as http:
            srv.kill()
            assert http.get("/healthz").status_code == 200
            ready = http.get("/readyz")
            assert ready.status_code == 503 and ready.json()["status"] == "unavailable"
            r = http.get("/v1/jobs")
            assert r.status_code == 503 and r.json()["error"] == "unavailable"
            srv.start()
            wait_until(lambda: http.get("/readyz").status_code == 200, 30, "ready again")
            assert http.get("/v1/jobs").json() == {"jobs": []}


def test_a_full_queue_is_a_422_naming_max_queued_jobs(redis_server, lightop, tmp_path):
    """One driver busy with a job whose setup waits (replica 1 of `zzz` has no worker), one job queued:
    the next POST goes past max_queued_jobs = 1."""
    stuck = {"network": "stuck2", "output": "zzz", "nodes": {"zzz": {"op": "direct", "placement": "cluster",
                                                                     "replicas": 2}}}
    with Coordinator(redis_server.url, tmp_path, concurrency=1, env={"LIGHTNET_LIMITS": '{"max_queued_jobs": 1}'}) as c:
        with c.client() as http:
            body = {"scene": EXAMPLE, "network": stuck, "spp": 1}
            first = http.post("/v1/jobs", json=body).json()
            wait_job(http, first["id"], timeout=60, states=("setup",))
            second = http.post("/v1/jobs", json=body)
            assert second.status_code == 202
            third = http.post("/v1/jobs", json=body)
            assert third.status_code == 422, third.text
            assert (third.json()["limit"], third.json()["field"]) == ("max_queued_jobs", "queue")
            for j in (first, second.json()):
                assert http.delete(f"/v1/jobs/{j['id']}").json()["state"] == "cancelled"


def test_api_only_coordinator_and_image_collection(redis_server, tmp_path):
    """--concurrency 0 serves the API only: a job posted there is rendered by another coordinator.
    Image folders of jobs whose record is gone are collected; live jobs' stay."""
    from lightnet.jobs.runner import JobRunner
    with Coordinator(redis_server.url, tmp_path, concurrency=0, data_dir=tmp_path / "data") as api, \
            Coordinator(redis_server.url, tmp_path, concurrency=1, data_dir=tmp_path / "data", name="renders"):
        with api.client() as http:
            j = http.post("/v1/jobs", json={"scene": EXAMPLE, "spp": 1}).json()
            done = wait_job(http, j["id"])
            assert done["state"] == "done" and done["attempts"][0]["coordinator"] == "renders"
            assert http.get(f"/v1/jobs/{j['id']}/image.png").status_code == 200
        runner = JobRunner(redis_server.url, tmp_path / "data", concurrency=1)
        (tmp_path / "data" / "jobs" / "j-long-gone").mkdir(parents=True)
        (tmp_path / "data" / "scenes" / ("f" * 64)).mkdir(parents=True)  # a scene the store no longer has
        live_scenes = {d.name for d in (tmp_path / "data" / "scenes").iterdir()} - {"f" * 64}
        assert live_scenes, "the job's scene was fetched into the data directory"
        assert sorted(runner.collect_images(min_age_s=0)) == sorted(["j-long-gone", "f" * 64])
        assert (tmp_path / "data" / "jobs" / j["id"] / "image.exr").is_file()
        assert {d.name for d in (tmp_path / "data" / "scenes").iterdir()} == live_scenes
