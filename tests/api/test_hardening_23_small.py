"""Issue 23, item 6: a preset name longer than any file name is a 422 (was a 500, File name too
long); max_queued_jobs holds under concurrent submits (checked and queued in one script: limit 5,
100 concurrent submits queued 9); a 5 MB scene id is not echoed back in the 422; a TLS URL that
turns verification off is warned about; a body that stops arriving is a 408 after
LIGHTNET_BODY_TIMEOUT_S instead of holding the connection forever."""

from __future__ import annotations

import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from lightnet.distribution.keys import JOBS_QUEUE
from lightnet.jobs.store import JobStore

from helpers.coordinator import Coordinator
from helpers.jobs import drain
from helpers.scene_docs import CORNELL

from lightnet_coordinator.settings import redis_url_warnings


@pytest.fixture(scope="module")
def small(redis_server, tmp_path_factory):
    env = {"LIGHTNET_LIMITS": json.dumps({"max_queued_jobs": 5}), "LIGHTNET_BODY_TIMEOUT_S": "2"}
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("small"), env=env, concurrency=0) as coord:
        yield coord


@pytest.fixture(scope="module")
def scene_id(small):
    with small.client() as c:
        r = c.post("/v1/scenes", content=CORNELL.read_bytes(), headers={"Content-Type": "application/yaml"})
        assert r.status_code == 201, r.text
        return r.json()["id"]


def test_a_preset_name_longer_than_a_file_name_is_a_422(small, scene_id):
    with small.client() as c:
        for n in (251, 300, 5000):
            r = c.post("/v1/jobs", json={"scene": scene_id, "network": "p" * n})
            assert r.status_code == 422, (n, r.status_code, r.text[:300])
            assert r.json()["problems"][0]["path"] == "network"
            assert len(r.content) < 4000


def test_a_huge_id_is_not_echoed(small):
    with small.client() as c:
        r = c.post("/v1/jobs", json={"scene": "s" * (5 << 20)})
        assert r.status_code == 422, r.text[:300]
        assert len(r.content) < 10_000, len(r.content)
        assert "cut" in r.json()["message"] or len(r.json()["message"]) < 2000


def test_max_queued_jobs_holds_under_concurrent_submits(small, scene_id, redis_server):
    store = JobStore(redis_server.client())
    drain(store)
    body = {"scene": scene_id, "network": "direct", "spp": 1, "width": 8, "height": 8}
    with httpx.Client(base_url=small.url, timeout=60, limits=httpx.Limits(max_connections=100)) as c:
        with ThreadPoolExecutor(64) as ex:
            codes = list(ex.map(lambda _: c.post("/v1/jobs", json=body).status_code, range(100)))
    try:
        assert codes.count(202) == 5, sorted(codes)
        assert store.r.zcard(JOBS_QUEUE) == 5
        assert set(codes) == {202, 422}, set(codes)   # the others: the queue limit, by name
    finally:
        drain(store)


def test_tls_without_verification_is_warned_about():
    assert any("ssl_cert_reqs=none" in w for w in redis_url_warnings("rediss://h:6380/0?ssl_cert_reqs=none"))
    assert any("ssl_cert_reqs=optional" in w for w in redis_url_warnings("rediss://h/0?ssl_cert_reqs=OPTIONAL"))
    assert any("host name" in w for w in redis_url_warnings("rediss://h/0?ssl_check_hostname=false"))
    assert redis_url_warnings("rediss://h:6380/0?ssl_ca_certs=/ca.pem") == []
    assert redis_url_warnings("redis://127.0.0.1:6379/0") == []


def test_a_body_that_stops_arriving_is_a_408(small):
    head = (b"POST /v1/scenes HTTP/1.1\r\nHost: x\r\nContent-Type: application/yaml\r\n"
            b"Content-Length: 100000\r\n\r\n")
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", small.port), timeout=15) as s:
        s.sendall(head + b"scene: {}\n")
        try:
            got = s.recv(4096)
        except socket.timeout:
            got = b""
    took = time.monotonic() - t0
    assert got.startswith(b"HTTP/1.1 408"), got[:300]
    assert 1.5 < took < 6, took
    assert httpx.get(small.url + "/healthz").status_code == 200


def test_max_queued_jobs_holds_for_100_threads_on_the_store(redis_server):
    import threading

    from lightnet.jobs.limits import Limits
    from lightnet.jobs.store import JobSpec

    store = JobStore(redis_server.client())
    drain(store)
    spec, lim = JobSpec(scene="0" * 64, network="n", manifest={}, spp=1), Limits(max_queued_jobs=5)
    start = threading.Barrier(100)
    made = []

    def submit():
        s = JobStore(redis_server.client())
        start.wait()
        try:
            made.append(s.create(spec, lim))
        except Exception as exc:  # noqa: BLE001 - counted below: only the limit may refuse
            made.append(exc)
    threads = [threading.Thread(target=submit) for _ in range(100)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        ok = [m for m in made if isinstance(m, str)]
        assert len(ok) == 5 and store.r.zcard(JOBS_QUEUE) == 5, len(ok)   # the old check-then-queue: 10
        assert all("max_queued_jobs" in str(m) for m in made if not isinstance(m, str))
    finally:
        drain(store)


def test_metrics_read_redis_once_for_concurrent_scrapes(small, redis_server):
    from lightnet.jobs.limits import Limits
    from lightnet.jobs.store import JobSpec

    r = redis_server.client()
    store = JobStore(r)
    drain(store)
    spec = JobSpec(scene="0" * 64, network="n", manifest={}, spp=1)
    for _ in range(40):
        store.create(spec, Limits())
    drain(store)   # cancelled: still listed, so still counted

    def hgets() -> int:
        return int(r.info("commandstats").get("cmdstat_hget", {}).get("calls", 0))
    time.sleep(1.2)   # past the cache of an earlier scrape
    before = hgets()
    with httpx.Client(base_url=small.url, timeout=30) as c, ThreadPoolExecutor(10) as ex:
        pages = list(ex.map(lambda _: c.get("/metrics"), range(10)))
    used = hgets() - before
    assert all(p.status_code == 200 for p in pages)
    assert all('lightnet_jobs{state="cancelled"}' in p.text for p in pages)
    assert used <= 2 * 45, used   # one read (two if the scrapes straddle the 1 s cache); before: 10 x 40
