"""The coordinator HTTP API against ``lightnet render --cluster`` for the same job, and tiny-job throughput.

    .venv/bin/python bench/api.py [--size 128] [--spp 16] [--network pathtrace] [--rounds 3] [--tiny 100]

Starts a redis-server, one ``lightnet serve lightop`` worker and ``lightnet serve coordinator``
(uvicorn) on free ports. Every node of the network is placed on the cluster, so both paths use the
worker. Rows:

* ``render --cluster (in process)``: ``render_on_cluster`` timed around the call: what ``lightnet
  render --cluster`` spends after its imports and scene loading (the strict baseline).
* ``render --cluster (CLI process)``: the command itself, wall clock (includes Python start, imports,
  kernel loading).
* ``API: POST -> done``: from sending ``POST /v1/jobs`` to the ``done`` event on its SSE stream.

Target: the API within 5 % + 0.5 s of ``render --cluster``. Then ``--tiny`` jobs (32x32, 1 spp,
the ``direct`` preset) are POSTed back to back and waited for: jobs accepted per second and
completed per second. Last, the time from ``DELETE`` of a rendering job to its session keys being
gone (workers leave a session whose keys went within their poll, 0.2 s).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))
import tests_on_path  # noqa: E402,F401  (tests/ on sys.path: the test helpers)

from helpers.cluster import left_behind  # noqa: E402
from helpers.coordinator import Coordinator, sse  # noqa: E402
from lightnet.network import load_manifest, parse_manifest  # noqa: E402
from lightnet.render import RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from lightnet.cluster.frames import render_on_cluster  # noqa: E402
from lightnet.cluster.local import RedisServer, Workers  # noqa: E402

CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"


def on_cluster(name: str) -> dict:
    doc = copy.deepcopy(load_manifest(name).raw)
    doc["network"] = f"{name}-cluster"
    for nd in doc["nodes"].values():
        nd["placement"] = "cluster"
    return doc


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--network", default="pathtrace")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tiny", type=int, default=100)
    ap.add_argument("--concurrency", type=int, default=2)
    a = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="lightnet-bench-api-"))
    srv = RedisServer(work).start()
    workers = Workers(srv.url, work, args=["--log-level", "INFO"])   # the bench reads "leaving session" in its log
    name = workers.start("lightop").name
    workers.wait_alive(srv.client(), "lightop", [name])
    coord = Coordinator(srv.url, work, concurrency=a.concurrency).wait_ready()
    doc = yaml.safe_load(CORNELL.read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = a.size
    scene_path = work / "scene.yaml"
    scene_path.write_text(yaml.safe_dump(doc))
    mdoc = on_cluster(a.network)
    mpath = work / "net.yaml"
    mpath.write_text(yaml.safe_dump(mdoc))
    manifest = parse_manifest(mdoc, source="bench")
    threads = os.cpu_count() or 1
    rows: dict[str, list[float]] = {"render --cluster (in process)": [], "render --cluster (CLI process)": [],
                                    "API: POST -> done": []}
    try:
        http = httpx.Client(base_url=coord.url, timeout=120)
        sid = http.post("/v1/scenes", content=scene_path.read_bytes(),
                        headers={"Content-Type": "application/yaml"}).json()["id"]
        scene = load_scene(scene_path)
        settings = RenderSettings(spp=a.spp, seed=0, threads=threads)
        # warm-up: kernels compiled and cached in every process
        render_on_cluster(srv.url, scene, manifest, settings, scene_path)
        j = http.post("/v1/jobs", json={"scene": sid, "network": mdoc, "spp": a.spp, "seed": 0}).json()
        sse(http, j["id"])
        for _ in range(a.rounds):
            t = time.perf_counter()
            render_on_cluster(srv.url, scene, manifest, settings, scene_path)
            rows["render --cluster (in process)"].append(time.perf_counter() - t)
            t = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene_path), "--network",
                                str(mpath), "--spp", str(a.spp), "--seed", "0", "--cluster", srv.url, "-q",
                                "-o", str(work / "cli.exr")], capture_output=True, text=True, timeout=600)
            rows["render --cluster (CLI process)"].append(time.perf_counter() - t)
            assert p.returncode == 0, p.stderr
            t = time.perf_counter()
            j = http.post("/v1/jobs", json={"scene": sid, "network": mdoc, "spp": a.spp, "seed": 0}).json()
            ev = sse(http, j["id"])
            rows["API: POST -> done"].append(time.perf_counter() - t)
            assert ev[-1][2]["state"] == "done", ev[-1]
        base = min(rows["render --cluster (in process)"])
        print(f"\nsame job: {a.network} (all nodes on the cluster, 1 lightop worker), {a.size}x{a.size}, "
              f"{a.spp} spp, {a.rounds} rounds; load average {os.getloadavg()[0]:.1f}\n")
        print("| path | best | median | vs in-process best |")
        print("|---|---:|---:|---:|")
        for k, v in rows.items():
            print(f"| {k} | {min(v):.3f} s | {statistics.median(v):.3f} s | {min(v) - base:+.3f} s "
                  f"({min(v) / base:.2f}x) |")
        api = min(rows["API: POST -> done"])
        print(f"\nAPI best within 5 % + 0.5 s of render --cluster (in process): "
              f"{'yes' if api <= base * 1.05 + 0.5 else 'NO'} ({api:.3f} s against {base * 1.05 + 0.5:.3f} s)")

        # tiny jobs: accept and complete rates
        tiny_scene = http.post("/v1/jobs", json={"scene": sid, "network": "direct", "spp": 1, "width": 32,
                                                 "height": 32}).json()
        sse(http, tiny_scene["id"])  # the 32x32 scene stored, kernels warm
        t0 = time.perf_counter()
        ids, lat = [], []
        for _ in range(a.tiny):
            t = time.perf_counter()
            r = http.post("/v1/jobs", json={"scene": tiny_scene["scene"], "network": "direct", "spp": 1})
            lat.append(time.perf_counter() - t)
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        t_accepted = time.perf_counter() - t0
        pending = set(ids)
        while pending:
            for jid in list(pending):
                st = http.get(f"/v1/jobs/{jid}").json()["state"]
                if st in ("done", "failed", "cancelled"):
                    assert st == "done", http.get(f"/v1/jobs/{jid}").json()
                    pending.discard(jid)
            time.sleep(0.05)
        t_done = time.perf_counter() - t0
        print(f"\ntiny jobs: {a.tiny} x (32x32, 1 spp, direct), coordinator concurrency {a.concurrency}\n")
        print("| | value |")
        print("|---|---:|")
        print(f"| accepted (POST 202) | {a.tiny / t_accepted:.1f} jobs/s (median POST {statistics.median(lat) * 1e3:.1f} ms) |")
        print(f"| completed | {a.tiny / t_done:.1f} jobs/s ({t_done:.2f} s for all) |")

        # cancel: DELETE to session keys gone
        r = srv.client()
        j = http.post("/v1/jobs", json={"scene": sid, "network": mdoc, "spp": max(64, a.spp * 8), "seed": 1}).json()
        sse(http, j["id"], stop=lambda ev: ev[1] == "tile")
        sess = http.get(f"/v1/jobs/{j['id']}").json()["session"]
        t = time.perf_counter()
        http.delete(f"/v1/jobs/{j['id']}")
        t_del = time.perf_counter() - t
        while left_behind(r, sess):
            time.sleep(0.005)
        gone = time.perf_counter() - t
        log = Path(workers.procs[0].log)
        deadline = time.monotonic() + 5
        while f"leaving session {sess}" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.01)
        left = time.perf_counter() - t
        print(f"\ncancel while rendering: DELETE answered in {t_del * 1e3:.0f} ms, session keys gone after "
              f"{gone * 1e3:.0f} ms, worker left the session after {left * 1e3:.0f} ms (target 2 s)")
    finally:
        coord.stop()
        workers.stop_all()
        srv.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
