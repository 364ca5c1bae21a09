"""Issue 24, item 6: logs and metrics by convention, against a real coordinator (uvicorn) and a real
``lightnet serve lightop`` worker on the module's redis-server, both logging JSON.

One cluster-placed job whose op waits at a gate (plugin_ops ``test_gated_direct``) keeps its session
alive while the tests look: JSON lines with the job, session and worker; one INFO line per state
change; one line when an event-stream client leaves; the Prometheus counters (per node, no session
label, never going down when the session ends), build info and the process collector."""

from __future__ import annotations

import json
import time
from datetime import datetime

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

import lightnet
from helpers.cluster import plugin_workers
from helpers.coordinator import Coordinator, preset
from helpers.jobs import wait_job
from lightnet.cluster.local import wait_until
from lightnet.distribution.keys import JobKeys
from lightnet_coordinator.models import EXAMPLE_SCENE

JSON_LOGS = {"LIGHTNET_LOG_FORMAT": "json"}
SPP, SIZE, TILE = 4, 16, 8     # 4 tiles of 8 x 8


def json_lines(path) -> list[dict]:
    """Every line of a process's log, each parsed as JSON (a line that is not fails the test)."""
    out = []
    for i, ln in enumerate(path.read_text().splitlines()):
        if ln.strip():
            try:
                out.append(json.loads(ln))
            except ValueError:
                pytest.fail(f"{path.name}:{i + 1} is not JSON: {ln[:300]!r}")
    return out


def scrape(http: httpx.Client) -> dict[str, list]:
    """/metrics parsed by prometheus_client's own parser: sample name -> [(labels, value)]."""
    r = http.get("/metrics")
    assert r.status_code == 200
    out: dict[str, list] = {}
    for fam in text_string_to_metric_families(r.text):
        for s in fam.samples:
            out.setdefault(s.name, []).append((s.labels, s.value))
    return out


def value(m: dict, name: str, **labels) -> float:
    got = [v for lab, v in m.get(name, []) if all(lab.get(k) == w for k, w in labels.items())]
    assert len(got) == 1, f"{name}{labels}: {m.get(name)}"
    return got[0]


@pytest.fixture(scope="module")
def cluster(redis_server, tmp_path_factory):
    """A JSON-logging lightop worker (``--log-format json``) and coordinator (LIGHTNET_LOG_FORMAT)."""
    wd = tmp_path_factory.mktemp("obs")
    w = plugin_workers(redis_server.url, wd)
    worker = w.start("lightop", "--log-format", "json")
    w.wait_alive(redis_server.client(), "lightop", [worker.name])
    try:
        with Coordinator(redis_server.url, wd, env=JSON_LOGS, concurrency=1, threads=1, plugin_ops=True,
                         name="coord-obs") as c:
            with c.client() as http:
                yield c, http, worker
    finally:
        w.stop_all()


@pytest.fixture(scope="module")
def gated_job(cluster, redis_server):
    """A cluster-placed job held at its gate after its first bundles: (job id, gate key, metrics
    before it was submitted, the id of a job queued behind it and cancelled)."""
    _, http, _ = cluster
    r = redis_server.client()
    gate = "t:obs:gate"
    r.set(gate, "1", ex=300)
    net = preset("direct")
    (node,) = net["nodes"].values()
    node.update(op="test_gated_direct", placement="cluster",
                # samples are keyed pixel * spp + s: the first tile row renders, the rest waits
                params={**node.get("params", {}), "gate": f"{redis_server.url} {gate}",
                        "hold_from": SIZE * TILE * SPP})
    net["network"] = "gated-direct"
    before = scrape(http)
    scene = {**EXAMPLE_SCENE, "camera": {**EXAMPLE_SCENE["camera"], "width": SIZE, "height": SIZE}}
    resp = http.post("/v1/jobs", json={"scene": scene, "network": net, "spp": SPP, "tile_size": TILE})
    assert resp.status_code == 202, resp.text
    jid = resp.json()["id"]
    wait_job(http, jid, timeout=120, states=("rendering", "done", "failed"))
    # a second job waits behind it (the coordinator drives one at a time) and is cancelled
    other = http.post("/v1/jobs", json={"scene": EXAMPLE_SCENE, "network": "direct", "spp": 1}).json()["id"]
    assert http.delete(f"/v1/jobs/{other}").json()["state"] == "cancelled"
    yield jid, gate, before, other
    r.delete(gate)


def test_every_line_is_json_with_the_job_session_and_worker(cluster, gated_job):
    c, http, worker = cluster
    jid, *_ = gated_job
    wait_until(lambda: any(d.get("job") == jid and d["msg"].endswith(": rendering") for d in json_lines(c.log)),
               60, "the rendering line", logs=[c.log])
    lines = json_lines(c.log)
    for d in lines:
        assert {"ts", "level", "logger", "msg"} <= set(d), d
        datetime.fromisoformat(d["ts"].replace("Z", "+00:00"))   # ISO 8601
        assert d["level"] in ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")
    assert any(d["msg"].startswith("lightnet serve coordinator: http://") for d in lines)
    rendering = [d for d in lines if d.get("job") == jid and d["msg"] == f"job {jid}: rendering"]
    assert len(rendering) == 1, rendering
    assert rendering[0]["level"] == "INFO" and rendering[0]["worker"] == "coord-obs"
    session = rendering[0]["session"]
    assert session == http.get(f"/v1/jobs/{jid}").json()["session"]
    # the worker's lines: JSON as well, each naming the worker
    wl = json_lines(worker.log)
    assert wl and all(d.get("worker") == worker.name and d.get("service") == "lightop" for d in wl), wl[:3]
    assert any(d["msg"].startswith(f"lightnet serve lightop: {worker.name}") for d in wl)
    # the lines of the thread serving the job's replica name the session and the node
    serving = [d for d in wl if d["msg"].startswith("serving ")]
    assert serving and all(d.get("session") == session and d.get("node") == "direct" for d in serving), serving


def test_an_event_stream_client_leaving_is_one_line_naming_the_job(cluster, gated_job):
    c, http, _ = cluster
    jid, *_ = gated_job
    with http.stream("GET", f"/v1/jobs/{jid}/events") as resp:
        assert resp.status_code == 200
        for n, _ in enumerate(resp.iter_lines()):
            if n >= 6:
                break   # leaves while the job still runs (held at its gate)
    left = lambda: [d for d in json_lines(c.log) if "event stream client left" in d["msg"]]  # noqa: E731
    wait_until(lambda: left(), 30, "the client-left line", logs=[c.log])
    time.sleep(1.0)   # room for any line the stream would still write after
    (line,) = left()
    assert line["job"] == jid and line["level"] == "INFO" and jid in line["msg"]
    assert not [d for d in json_lines(c.log) if "socket.send() raised exception" in d["msg"]]


def test_a_client_leaving_a_long_replay_is_one_line_not_a_warning_per_event(cluster, gated_job, redis_server):
    """The spam of issue 24 (65 ``socket.send() raised exception.`` lines): a client that leaves
    while the server replays a long event stream: 20000 more events of the running job (as many
    tiles would leave), the client reads the first line and leaves."""
    c, http, _ = cluster
    other = gated_job[0]
    r = redis_server.client()
    p = r.pipeline(transaction=False)
    for i in range(20000):
        p.xadd(JobKeys(other).events, {"e": "tile", "d": json.dumps({"index": i, "pad": "x" * 400})})
    p.execute()
    with http.stream("GET", f"/v1/jobs/{other}/events") as resp:
        assert resp.status_code == 200
        next(resp.iter_lines())
    left = lambda: [d for d in json_lines(c.log) if "event stream client left" in d["msg"] and d.get("job") == other]  # noqa: E731
    wait_until(lambda: len(left()) == 2, 30, "the client-left line", logs=[c.log])   # this and the earlier test's
    time.sleep(1.0)
    assert len(left()) == 2
    spam = [d for d in json_lines(c.log) if "socket.send() raised exception" in d["msg"]]
    assert not spam, f"{len(spam)} socket.send() warnings"


def test_the_access_log_is_off_by_default_and_on_when_asked(cluster, redis_server, tmp_path):
    c, http, _ = cluster
    assert http.get("/healthz").status_code == 200
    assert not [d for d in json_lines(c.log) if d["logger"] == "uvicorn.access"]
    with Coordinator(redis_server.url, tmp_path, env={**JSON_LOGS, "LIGHTNET_ACCESS_LOG": "1"},
                     concurrency=0) as a, a.client() as h:
        assert h.get("/healthz").status_code == 200
        wait_until(lambda: [d for d in json_lines(a.log) if d["logger"] == "uvicorn.access"], 10, "an access line")
        (line,) = [d for d in json_lines(a.log) if d["logger"] == "uvicorn.access" and "/healthz" in d["msg"]]
        assert line["level"] == "INFO" and "200" in line["msg"]


def test_counters_per_node_without_session_labels_that_never_go_down(cluster, gated_job, redis_server):
    _, http, _ = cluster
    jid, gate, before, _ = gated_job
    # while the session lives: the node's gauges and counters, labelled by node only
    wait_until(lambda: scrape(http).get("lightnet_node_requests_total") and
               value(scrape(http), "lightnet_node_requests_total", node="direct") > 0, 60, "requests counted")
    live = scrape(http)
    for name, samples in live.items():
        assert not name.endswith("_per_second"), name
        for labels, _ in samples:
            assert "session" not in labels, (name, labels)
    for g in ("lightnet_node_stream_length", "lightnet_node_pending", "lightnet_node_in_flight"):
        assert value(live, g, node="direct") >= 0
    assert value(live, "lightnet_node_bundles_total", node="direct") > 0
    seen = value(live, "lightnet_node_requests_total", node="direct")

    redis_server.client().delete(gate)
    done = wait_job(http, jid, timeout=120)
    assert done["state"] == "done", done
    wait_until(lambda: not http.get("/v1/cluster").json()["sessions"], 30, "the session ended")
    time.sleep(1.2)   # past the scrape cache
    after = scrape(http)
    # the session and its counters are gone from Redis; the totals stay, and grew by the rest
    assert value(after, "lightnet_node_requests_total", node="direct") >= seen
    assert not after.get("lightnet_node_stream_length")   # no live session: no gauge series
    d = lambda name, **lab: value(after, name, **lab) - value(before, name, **lab)  # noqa: E731
    assert d("lightnet_jobs_submitted_total") == 2
    assert d("lightnet_jobs_finished_total", state="done") == 1
    assert d("lightnet_jobs_finished_total", state="cancelled") == 1
    assert d("lightnet_jobs_finished_total", state="failed") == 0
    assert d("lightnet_tiles_total") == (SIZE // TILE) ** 2
    assert value(after, "lightnet_build_info", version=lightnet.__version__) == 1
    assert value(after, "process_cpu_seconds_total") > 0
    assert value(after, "process_resident_memory_bytes") > 0


def test_job_state_changes_are_one_info_line_each(cluster, gated_job):
    c, http, _ = cluster
    jid = gated_job[0]
    assert wait_job(http, jid, timeout=120)["state"] == "done"
    said = [d["msg"].split(": ", 1)[1].split(" ", 1)[0] for d in json_lines(c.log)
            if d.get("job") == jid and d["logger"] == "lightnet.jobs" and d["msg"].startswith(f"job {jid}: ")]
    assert said == ["queued", "setup", "rendering", "done"], said
    other = gated_job[3]   # cancelled through the API while queued: said by the API's part
    said = [d["msg"] for d in json_lines(c.log) if d.get("job") == other and d["logger"] == "lightnet.jobs"]
    assert [m.split(": ", 1)[1].split(" ", 1)[0] for m in said] == ["queued", "cancelled"], said
    assert said[1] == f"job {other}: cancelled (cancelled by request)"
