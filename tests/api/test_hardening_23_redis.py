"""Issue 23, item 5: Redis outages answered. A hung Redis (SIGSTOP) gets 503 from /readyz and the
API within about 3 s (it hung them for as long as Redis did, then said 'ready'); a full Redis
gets 507 'full' and /readyz says why; a coordinator on a Redis without persistence says at start
that jobs will not survive a restart; an event stream whose job vanishes ends with an event
saying so (it ended with no final event)."""

from __future__ import annotations

import os
import signal
import threading
import time

import httpx
import pytest

from lightnet.cluster.local import RedisServer

from helpers.coordinator import Coordinator, sse
from helpers.scene_docs import CORNELL


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    """A Redis of this module's own (stopped, filled, flushed here) and an API-only coordinator."""
    work = tmp_path_factory.mktemp("outage")
    with RedisServer(work) as srv:
        with Coordinator(srv.url, work, concurrency=0) as coord:
            yield srv, coord


def _timed(c: httpx.Client, method: str, url: str, **kw) -> tuple[httpx.Response, float]:
    t0 = time.monotonic()
    r = c.request(method, url, **kw)
    return r, time.monotonic() - t0


def test_it_says_at_start_that_jobs_do_not_survive_a_restart(own):
    _, coord = own
    log = coord.log.read_text()
    assert "jobs will not survive a Redis restart" in log, log[-2000:]


def test_a_hung_redis_is_503_within_3_s_and_ready_again_after(own):
    srv, coord = own
    with coord.client() as c:
        assert c.get("/readyz").status_code == 200
        os.kill(srv.proc.pid, signal.SIGSTOP)
        try:
            for method, url in (("GET", "/readyz"), ("GET", "/v1/jobs"), ("GET", "/v1/jobs/j-0123456789abcdef"),
                                ("GET", "/v1/cluster")):
                r, took = _timed(c, method, url)
                assert r.status_code == 503, (url, r.status_code, r.text)
                assert took < 3.5, (url, took)
            assert c.get("/readyz").json()["status"] == "unavailable"
            r, took = _timed(c, "GET", "/healthz")   # liveness does not ask Redis
            assert r.status_code == 200 and took < 1.0
        finally:
            os.kill(srv.proc.pid, signal.SIGCONT)
        deadline = time.monotonic() + 10
        while c.get("/readyz").status_code != 200:
            assert time.monotonic() < deadline, "not ready again after SIGCONT"
            time.sleep(0.1)
        assert c.get("/v1/jobs").status_code == 200


def test_a_full_redis_is_507_and_readiness_says_why(own):
    srv, coord = own
    r = srv.client()
    used = int(r.info("memory")["used_memory"])
    r.config_set("maxmemory-policy", "noeviction")
    r.config_set("maxmemory", str(used + 64 * 1024))
    try:
        r.set("ballast", b"x" * (80 * 1024))   # under the limit when written; now past it
    except Exception:  # noqa: BLE001 - already past it: full either way
        pass
    try:
        with coord.client() as c:
            up = c.post("/v1/scenes", content=CORNELL.read_bytes(), headers={"Content-Type": "application/yaml"})
            assert up.status_code == 507, (up.status_code, up.text)
            assert up.json()["error"] == "full" and "maxmemory" in up.json()["message"]
            ready = c.get("/readyz")
            assert ready.status_code == 503 and ready.json()["status"] == "full", ready.text
            assert "maxmemory" in ready.json()["reason"]
    finally:
        r.delete("ballast")
        r.config_set("maxmemory", "0")
    with coord.client() as c:
        assert c.get("/readyz").status_code == 200


def test_an_event_stream_whose_job_vanishes_ends_saying_so(own):
    srv, coord = own
    with coord.client() as c:
        sid = c.post("/v1/scenes", content=CORNELL.read_bytes(), headers={"Content-Type": "application/yaml"})
        assert sid.status_code == 201, sid.text
        j = c.post("/v1/jobs", json={"scene": sid.json()["id"], "network": "direct", "spp": 1, "width": 8,
                                     "height": 8})
        assert j.status_code == 202, j.text   # stays queued: this coordinator drives no jobs
        got: list = []
        t = threading.Thread(target=lambda: got.extend(sse(c, j.json()["id"], timeout=30)))
        t.start()
        time.sleep(1.5)
        srv.client().flushall()   # what a Redis restarted without persistence leaves
        t.join(timeout=20)
        assert not t.is_alive(), "the stream did not end"
    assert got and got[0][1] == "state", got
    assert got[-1][1] == "gone" and "vanished" in got[-1][2]["reason"], got[-1]
