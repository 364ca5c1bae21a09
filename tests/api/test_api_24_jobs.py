"""Issue 24, item 5 against real coordinators (uvicorn) on the module's redis-server, with a cluster
key (job records signed): a job's name and metadata and the list's filters, cursor pagination,
requeue of a cancelled job, a queued job's new priority, the EXR metadata of a job's image, and the
CLI's --name/--meta/requeue.

The first tests run on an API-only coordinator (concurrency 0): its jobs stay queued. The last ones
drain the queue and start a coordinator that renders."""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.coordinator import Coordinator
from helpers.jobs import drain, wait_job
from lightnet.distribution.keys import JOBS_QUEUE, JobKeys
from lightnet.io.exr import read_exr_metadata
from lightnet.jobs.store import JobStore
from lightnet_coordinator.models import EXAMPLE_SCENE

KEY = secrets.token_hex(32)
ENV = {"LIGHTNET_CLUSTER_KEY": KEY}


@pytest.fixture(scope="module")
def api(redis_server, tmp_path_factory):
    """A coordinator that serves the API only: jobs stay queued."""
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("api24"), env=ENV, concurrency=0) as c:
        with c.client() as http:
            yield c, http


def submit(http, **kw):
    r = http.post("/v1/jobs", json={"scene": EXAMPLE_SCENE, "network": "direct", "spp": 1, **kw})
    assert r.status_code == 202, r.text
    return r.json()


def test_name_and_metadata_are_kept_shown_and_filtered(api):
    _, http = api
    tag = secrets.token_hex(4)
    a = submit(http, name=f"shot-{tag}", metadata={"project": tag, "seq": "010"})
    b = submit(http, name=f"shot-{tag}", metadata={"project": tag, "seq": "020"})
    c = submit(http, name=f"other-{tag}", metadata={"project": tag})
    assert a["name"] == f"shot-{tag}" and a["metadata"] == {"project": tag, "seq": "010"}
    assert a["requeued_from"] is None
    got = http.get(f"/v1/jobs/{a['id']}").json()
    assert got["name"] == f"shot-{tag}" and got["metadata"]["seq"] == "010"
    ids = lambda r: [j["id"] for j in r.json()["jobs"]]  # noqa: E731
    assert ids(http.get("/v1/jobs", params={"name": f"shot-{tag}"})) == [b["id"], a["id"]]
    assert ids(http.get("/v1/jobs", params={"meta.project": tag})) == [c["id"], b["id"], a["id"]]
    assert ids(http.get("/v1/jobs", params={"meta.project": tag, "meta.seq": "020"})) == [b["id"]]
    assert ids(http.get("/v1/jobs", params={"name": f"shot-{tag}", "meta.seq": "030"})) == []


@pytest.mark.parametrize("body, field", [
    ({"name": "x" * 201}, "name"),
    ({"metadata": {"k": "v" * 257}}, "metadata"),
    ({"metadata": {"k" * 65: "v"}}, "metadata"),
    ({"metadata": {f"k{i}": "v" for i in range(33)}}, "metadata"),
    ({"metadata": {"k": 1}}, "metadata"),
    ({"metadata": {"k": {"nested": "x"}}}, "metadata"),
])
def test_bad_name_or_metadata_is_422_naming_the_field(api, body, field):
    _, http = api
    r = http.post("/v1/jobs", json={"scene": EXAMPLE_SCENE, "spp": 1, **body})
    assert r.status_code == 422, r.text
    assert field in r.text


def test_the_library_checks_the_same_bounds():
    from lightnet.errors import RequestError
    from lightnet.jobs.store import check_labels
    with pytest.raises(RequestError, match="^metadata.k: "):
        check_labels("", {"k": "v" * 300})
    with pytest.raises(RequestError, match="^name: "):
        check_labels("n" * 201, {})
    check_labels("n" * 200, {f"k{i}": "v" * 256 for i in range(32)})


def test_name_and_metadata_are_signed(api, redis_server):
    """A metadata value changed in Redis (the spec rewritten) breaks the record's signature: the job
    is no longer shown (as any forged record)."""
    _, http = api
    j = submit(http, name="signed", metadata={"owner": "alice"})
    r = redis_server.client()
    k = JobKeys(j["id"]).record
    spec = json.loads(r.hget(k, "spec"))
    assert spec["name"] == "signed" and spec["metadata"] == {"owner": "alice"}
    spec["metadata"]["owner"] = "mallory"
    r.hset(k, "spec", json.dumps(spec))
    assert http.get(f"/v1/jobs/{j['id']}").status_code == 404
    r.zrem(JOBS_QUEUE, j["id"])


def test_cursor_pages_are_newest_first_and_stable_while_jobs_are_added(api):
    _, http = api
    tag = secrets.token_hex(4)
    made = [submit(http, metadata={"page": tag})["id"] for _ in range(7)]
    q = {"meta.page": tag, "limit": 3}
    p1 = http.get("/v1/jobs", params=q).json()
    assert [j["id"] for j in p1["jobs"]] == made[::-1][:3] and p1["next_cursor"]
    late = submit(http, metadata={"page": tag})["id"]   # added between pages: not on a later page
    p2 = http.get("/v1/jobs", params={**q, "cursor": p1["next_cursor"]}).json()
    p3 = http.get("/v1/jobs", params={**q, "cursor": p2["next_cursor"]}).json()
    assert [j["id"] for j in p2["jobs"]] == made[::-1][3:6]
    assert [j["id"] for j in p3["jobs"]] == made[::-1][6:] and "next_cursor" not in p3
    assert late == http.get("/v1/jobs", params={**q, "limit": 1}).json()["jobs"][0]["id"]
    # the default page size is 100, at most 1000; a cursor that is not one is a 422 naming it
    assert http.get("/v1/jobs", params={"limit": 1001}).status_code == 422
    bad = http.get("/v1/jobs", params={"cursor": "not-a-cursor"})
    assert bad.status_code == 422 and "cursor" in bad.json()["message"]


def test_patch_priority_of_a_queued_job_moves_it_in_the_queue(api, redis_server):
    _, http = api
    store = JobStore(redis_server.client())
    drain(store)
    first, second = submit(http)["id"], submit(http)["id"]
    queue = lambda: [i.decode() for i in store.r.zrange(JOBS_QUEUE, 0, -1)]  # noqa: E731
    assert queue() == [first, second]
    r = http.patch(f"/v1/jobs/{second}", json={"priority": 10})
    assert r.status_code == 200 and r.json()["priority"] == 10
    assert queue() == [second, first]
    # back to 0: its arrival keeps its place among equals (after the older one)
    assert http.patch(f"/v1/jobs/{second}", json={"priority": 0}).json()["priority"] == 0
    assert queue() == [first, second]
    assert http.patch(f"/v1/jobs/{second}", json={"priority": 101}).status_code == 422
    assert http.patch(f"/v1/jobs/{second}", json={"state": "done"}).status_code == 422
    assert http.patch("/v1/jobs/j-0000000000000000", json={"priority": 1}).status_code == 404
    http.delete(f"/v1/jobs/{first}")
    r = http.patch(f"/v1/jobs/{first}", json={"priority": 5})
    assert r.status_code == 409 and "cancelled" in r.json()["message"]
    drain(store)


def test_requeue_of_a_cancelled_job_and_409_for_a_queued_one(api, redis_server):
    _, http = api
    j = submit(http, name="again", metadata={"try": "1"}, priority=3)
    r = http.post(f"/v1/jobs/{j['id']}/requeue")
    assert r.status_code == 409 and "queued" in r.json()["message"]
    http.delete(f"/v1/jobs/{j['id']}")
    r = http.post(f"/v1/jobs/{j['id']}/requeue")
    assert r.status_code == 202, r.text
    new = r.json()
    assert r.headers["Location"] == f"/v1/jobs/{new['id']}" and new["id"] != j["id"]
    assert new["state"] == "queued" and new["requeued_from"] == j["id"]
    for f in ("name", "metadata", "priority", "spp", "seed", "scene", "network", "width", "height"):
        assert new[f] == j[f], f
    assert http.post("/v1/jobs/j-0000000000000000/requeue").status_code == 404
    drain(JobStore(redis_server.client()))


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "lightnet.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **ENV})


def test_cli_name_meta_filters_and_requeue(api, tmp_path):
    from helpers.scene_docs import scene_file
    coord, http = api
    tag = secrets.token_hex(4)
    scene = scene_file(tmp_path, 16)
    p = cli("submit", scene, "--spp", 1, "--server", coord.url, "--no-wait", "--json", "--name", f"cli-{tag}",
            "--meta", f"project={tag}", "--meta", "shot=a=b")
    assert p.returncode == 0, p.stderr
    job = json.loads(p.stdout)
    assert job["name"] == f"cli-{tag}" and job["metadata"] == {"project": tag, "shot": "a=b"}
    ls = cli("jobs", "--server", coord.url, "--json", "--name", f"cli-{tag}", "--meta", f"project={tag}")
    assert ls.returncode == 0, ls.stderr
    assert [j["id"] for j in json.loads(ls.stdout)] == [job["id"]]
    none = cli("jobs", "--server", coord.url, "--json", "--meta", f"project=x{tag}")
    assert none.returncode == 0 and json.loads(none.stdout) == []
    bad = cli("submit", scene, "--server", coord.url, "--no-wait", "--meta", "novalue")
    assert bad.returncode != 0 and "--meta" in bad.stderr
    assert cli("job", "requeue", job["id"], "--server", coord.url).returncode != 0   # still queued: 409
    http.delete(f"/v1/jobs/{job['id']}")
    rq = cli("job", "requeue", job["id"], "--server", coord.url, "--json")
    assert rq.returncode == 0, rq.stderr
    assert json.loads(rq.stdout)["requeued_from"] == job["id"]


def test_a_finished_jobs_exr_has_its_metadata_and_a_done_job_is_not_requeued(redis_server, tmp_path):
    store = JobStore(redis_server.client())
    drain(store)
    with Coordinator(redis_server.url, tmp_path, env=ENV, concurrency=1) as c, c.client() as http:
        j = submit(http, name="exr", seed=7, spp=2)
        done = wait_job(http, j["id"])
        assert done["state"] == "done", done
        meta = read_exr_metadata(c.data_dir / "jobs" / j["id"] / "image.exr")
        assert meta["job"] == j["id"] and meta["network"] == "direct" and meta["name"] == "exr"
        assert meta["spp"] == 2 and int(meta["seed"]) == 7
        for t in ("created", "started", "finished"):
            assert meta[t].startswith("20"), meta
        assert "render_frame_seconds" in meta
        r = http.post(f"/v1/jobs/{j['id']}/requeue")
        assert r.status_code == 409 and "done" in r.json()["message"]
        assert http.patch(f"/v1/jobs/{j['id']}", json={"priority": 1}).status_code == 409


def test_a_failed_jobs_logs_and_its_requeue(redis_server, tmp_path):
    """A cluster-placed job without a lightop worker fails (after no_worker_timeout): its logs hold
    the notice naming the node and the failure, with the coordinator; requeued, it is a new job."""
    store = JobStore(redis_server.client())
    drain(store)
    env = {**ENV, "LIGHTNET_CLUSTER_OPTIONS": json.dumps({"no_worker_timeout": 1, "ready_timeout": 5})}
    with Coordinator(redis_server.url, tmp_path, env=env, concurrency=1, name="coord-logs") as c, \
            c.client() as http:
        j = submit(http, placement="cluster", name="no-workers", metadata={"k": "v"})
        failed = wait_job(http, j["id"], timeout=120)
        assert failed["state"] == "failed", failed
        r = http.get(f"/v1/jobs/{j['id']}/logs")
        assert r.status_code == 200, r.text
        entries = r.json()["entries"]
        errors = [e for e in entries if e["level"] == "error"]
        assert len(errors) == 1 and errors[0]["message"].startswith("failed: ")
        assert failed["reason"] in errors[0]["message"]
        assert all(e["coordinator"] and e["coordinator"].startswith("coord-logs") for e in entries), entries
        warnings = [e for e in entries if e["level"] == "warning"]
        assert any(e["node"] == "direct" and "direct" in e["message"] for e in warnings), entries
        assert entries[-1] == errors[0]   # the notice that led to it comes first
        rq = http.post(f"/v1/jobs/{j['id']}/requeue")
        assert rq.status_code == 202, rq.text
        new = rq.json()
        assert new["requeued_from"] == j["id"] and new["name"] == "no-workers" and new["metadata"] == {"k": "v"}
        assert new["placement"] == "cluster"
        http.delete(f"/v1/jobs/{new['id']}")
        done = wait_job(http, new["id"], timeout=60)
        cancelled = http.get(f"/v1/jobs/{new['id']}/logs").json()["entries"]
        assert done["state"] == "cancelled" and cancelled[-1]["level"] == "warning"
        assert cancelled[-1]["message"] == "cancelled: cancelled by request"
        assert http.get("/v1/jobs/j-0000000000000000/logs").status_code == 404


def test_the_coordinator_acl_user_of_docs_security_allows_the_new_job_calls(tmp_path):
    """Names, pages, priority, requeue and logs use only commands the coordinator's ACL line allows."""
    import redis as redislib

    from lightnet.cluster.local import RedisServer
    from lightnet.jobs.limits import Limits
    from lightnet.jobs.store import JobSpec
    docs = Path(__file__).resolve().parents[2] / "docs" / "security.md"
    rule = next(line.split() for line in docs.read_text().splitlines() if line.startswith("ACL SETUSER coordinator "))
    with RedisServer(tmp_path) as srv:
        srv.client().execute_command(*[w.replace("CHANGE-ME-", "test-pw-") for w in rule])
        r = redislib.Redis(host="127.0.0.1", port=srv.port, username="coordinator", password="test-pw-coordinator")
        store, limits = JobStore(r), Limits()
        spec = JobSpec(scene="0" * 64, network="direct", manifest={}, name="acl", metadata={"k": "v"})
        a, b = store.create(spec, limits), store.create(spec, limits)
        jobs, cursor = store.page(limit=1, meta={"k": "v"})
        assert [j["id"] for j in jobs] == [b] and cursor
        assert [j["id"] for j in store.page(limit=1, cursor=cursor)[0]] == [a]
        assert store.set_priority(a, 5) and r.zrange(JOBS_QUEUE, 0, 0) == [a.encode()]
        store.cancel(a)
        again = store.requeue(a, limits)
        assert store.get(again)["requeued_from"] == a
        assert store.logs(a)[-1]["message"] == "cancelled: cancelled by request"
