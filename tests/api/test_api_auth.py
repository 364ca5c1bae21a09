"""Auth: with LIGHTNET_API_TOKEN set every /v1 endpoint needs the bearer token (health stays open);
the Redis URL carries a password (redis-server --requirepass) and every service uses it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import redis

from lightnet.cluster.local import RedisServer

from helpers.cluster import plugin_workers
from helpers.coordinator import Coordinator, sse
from helpers.jobs import wait_job
from helpers.scene_docs import CORNELL, scene_file

TOKEN = "t0ken-with-some-length"
PASSWORD = "s3cret-redis-pw"


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    work = tmp_path_factory.mktemp("auth")
    with RedisServer(work, password=PASSWORD) as srv:
        url = f"redis://:{PASSWORD}@127.0.0.1:{srv.port}/0"
        r = srv.client()
        with pytest.raises(redis.AuthenticationError):
            redis.Redis(port=srv.port, socket_timeout=2).ping()  # the password is really required
        workers = plugin_workers(url, work)
        try:
            name = workers.start("lightop").name
            workers.wait_alive(r, "lightop", [name])
            with Coordinator(url, work, env={"LIGHTNET_API_TOKEN": TOKEN}) as coord:
                yield coord, r, work
        finally:
            workers.stop_all()


def test_token_required_everywhere_under_v1_and_health_open(secured):
    coord, _, _ = secured
    with coord.client() as anon, coord.client("wrong-token-of-same-len") as wrong:
        for method, url in (("GET", "/v1/jobs"), ("POST", "/v1/jobs"), ("GET", "/v1/jobs/j-x"),
                            ("DELETE", "/v1/jobs/j-x"), ("GET", "/v1/jobs/j-x/image.exr"),
                            ("GET", "/v1/jobs/j-x/image.png"), ("GET", "/v1/jobs/j-x/events"),
                            ("POST", "/v1/scenes"), ("GET", "/v1/networks"), ("POST", "/v1/networks/validate"),
                            ("GET", "/v1/cluster")):
            for c in (anon, wrong):
                r = c.request(method, url)
                assert r.status_code == 401, (method, url, r.status_code, r.text)
                assert r.json()["error"] == "unauthorized" and r.headers["www-authenticate"] == "Bearer"
        for url in ("/healthz", "/readyz", "/metrics", "/openapi.json"):
            assert anon.get(url).status_code == 200, url
        assert anon.get("/v1/jobs", headers={"Authorization": f"Basic {TOKEN}"}).status_code == 401
    schema = coord.client().get("/openapi.json").json()
    assert "HTTPBearer" in schema["components"]["securitySchemes"]


def test_a_cluster_job_over_a_password_protected_redis(secured, tmp_path):
    coord, r, work = secured
    with coord.client(TOKEN) as http:
        sid = http.post("/v1/scenes", content=CORNELL.read_bytes(),
                        headers={"Content-Type": "application/yaml"}).json()["id"]
        j = http.post("/v1/jobs", json={"scene": sid, "network": "direct", "spp": 1, "width": 24, "height": 24,
                                        "placement": "cluster"})
        assert j.status_code == 202, j.text
        events = sse(http, j.json()["id"])
        assert events[-1][2]["state"] == "done", events[-1]
        done = wait_job(http, j.json()["id"])
        assert done["nodes"][0]["requests"] > 0  # the lightop worker (password URL) served it
        assert http.get(f"/v1/jobs/{done['id']}/image.png").status_code == 200
    # the password never reaches a log
    for log in list(work.glob("*.log")):
        assert PASSWORD not in log.read_text(errors="replace"), log
    # the CLI client with --token
    out = tmp_path / "o.png"
    small = scene_file(tmp_path, 16, "s.yaml")
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "submit", str(small), "--spp", "1", "-q",
                        "--server", coord.url, "--token", TOKEN, "-o", str(out)],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert p.returncode == 0, p.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "jobs", "--server", coord.url],
                       capture_output=True, text=True, timeout=60, env={**os.environ, "LIGHTNET_API_TOKEN": ""})
    assert p.returncode == 2 and "401" in p.stderr


def test_a_failing_job_says_why_and_keeps_the_password_out(secured, tmp_path):
    url = f"redis://:{PASSWORD}@127.0.0.1:{secured[1].connection_pool.connection_kwargs['port']}/0"
    # Never ready: its replicas are reached through a mux service and none runs (a node with more
    # replicas than workers is not stuck: it renders with those it has, issue 24).
    stuck = {"network": "never-ready", "output": "zzz",
             "nodes": {"zzz": {"op": "direct", "placement": "cluster", "replicas": 2}}}
    with Coordinator(url, tmp_path, env={"LIGHTNET_API_TOKEN": TOKEN,
                                         "LIGHTNET_CLUSTER_OPTIONS": '{"ready_timeout": 2, "mux": "service"}'}) as c:
        with c.client(TOKEN) as http:
            sid = http.post("/v1/scenes", content=CORNELL.read_bytes(),
                            headers={"Content-Type": "application/yaml"}).json()["id"]
            j = http.post("/v1/jobs", json={"scene": sid, "network": stuck, "spp": 1, "width": 8, "height": 8}).json()
            last = sse(http, j["id"])[-1]
            assert last[1] == "state" and last[2]["state"] == "failed" and "zzz:mux" in last[2]["reason"], last
            job = wait_job(http, j["id"])
            assert job["state"] == "failed" and "zzz:mux" in job["reason"] and PASSWORD not in job["reason"]
            for ext in ("png", "exr"):  # a failed job has no image: never an all-black one
                img = http.get(f"/v1/jobs/{j['id']}/image.{ext}")
                assert img.status_code == 409 and "failed" in img.json()["message"], img.text[:200]
    assert PASSWORD not in c.log.read_text(errors="replace")
