"""A bounded soak with chaos (issue 23, item 7): render jobs are submitted over HTTP for a few
minutes while lightop workers are killed (kill -9) and replaced at random, one coordinator is
killed and replaced, and Redis (AOF on) is killed and restarted. At the end every job must be
done and its image equal to the embedded render bit for bit.

    .venv/bin/python bench/soak.py --minutes 3          # the default: about 4 minutes in all
    .venv/bin/python bench/soak.py --minutes 1 --json out.json

Reports: jobs submitted / done / failed (with reasons), images identical, the chaos events, peak
RSS of every process (sampled every 0.25 s from /proc, so killed processes count too) and Redis
memory (INFO used_memory) before the first job and after the last. Exit status 1 if a job did not
finish or an image differs.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from lightnet.cluster.local import RedisServer, Workers, free_port, stop, wait_until

import tests_on_path  # noqa: F401  (tests/ on sys.path: the test helpers)
from helpers.coordinator import embedded, exr_from, preset
from helpers.scene_docs import scene_file

TERMINAL = ("done", "failed", "cancelled")


class Peaks:
    """Peak RSS per process name, sampled from /proc while the soak runs."""

    def __init__(self):
        self.procs: dict[str, int] = {}       # name -> pid (the latest process of that name)
        self.peak_mb: dict[str, float] = {}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)

    def watch(self, name: str, pid: int) -> None:
        self.procs[name] = pid

    def _loop(self) -> None:
        while not self._stop.wait(0.25):
            for name, pid in list(self.procs.items()):
                try:
                    status = Path(f"/proc/{pid}/status").read_text()
                except OSError:
                    continue
                for line in status.splitlines():
                    if line.startswith("VmRSS:"):
                        mb = int(line.split()[1]) / 1024
                        self.peak_mb[name] = max(self.peak_mb.get(name, 0.0), mb)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=3.0, help="how long jobs are submitted")
    ap.add_argument("--size", type=int, default=24, help="image side (pixels)")
    ap.add_argument("--spp", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2, help="lightop workers alive at once")
    ap.add_argument("--every", type=float, default=2.0, help="seconds between submits")
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--json", type=Path, help="write the report here too")
    a = ap.parse_args(argv)
    rnd = random.Random(a.seed)
    work = Path(tempfile.mkdtemp(prefix="lightnet-soak-"))
    data = work / "data"
    sp = scene_file(work, a.size)
    manifest = {**preset("pathtrace"), "network": "soak"}
    manifest["nodes"] = {n: {**nd, "placement": "cluster"} for n, nd in manifest["nodes"].items()}
    seeds = [0, 1, 2]
    events: list[str] = []
    t0 = time.monotonic()

    def say(msg: str) -> None:
        events.append(f"{time.monotonic() - t0:6.1f}s {msg}")
        print(events[-1], file=sys.stderr, flush=True)
    say.events = events

    srv = RedisServer(work)
    srv.args[srv.args.index("--appendonly") + 1] = "yes"     # AOF on, as compose and the chart run it
    srv.start()
    workers = Workers(srv.url, work, env={"LIGHTNET_CACHE": str(work / "cache")})
    try:
        return _soak(a, rnd, work, data, sp, manifest, seeds, say, srv, workers, t0)
    finally:   # whatever happened: no process of the soak outlives it
        stop(workers.procs)
        srv.kill()


def _soak(a, rnd, work, data, sp, manifest, seeds, say, srv, workers, t0) -> int:
    coords: dict[str, tuple] = {}
    events = say.events
    with Peaks() as peaks:
        peaks.watch("redis", srv.proc.pid)

        def start_worker():
            p = workers.start("lightop")
            peaks.watch(p.name, p.pid)
            return p

        def start_coord(label: str):
            port = free_port()
            p = workers.start("coordinator", "--port", str(port), "--data-dir", str(data), "--concurrency", "1",
                              "--threads", "1", name=f"{label}-{len(coords)}")
            url = f"http://127.0.0.1:{port}"
            wait_until(lambda: _ready(url), 90, f"coordinator {label}", poll=0.2, logs=[p.log])
            peaks.watch(p.name, p.pid)
            coords[label] = (p, url)
            return p

        lightops = [start_worker() for _ in range(a.workers)]
        workers.wait_alive(srv.client(), "lightop", [p.name for p in lightops])
        start_coord("coordA")
        start_coord("coordB")
        redis_before = int(srv.client().info("memory")["used_memory"])
        http = httpx.Client(timeout=30)
        scene_id = None
        while scene_id is None:
            r = http.post(coords["coordA"][1] + "/v1/scenes", content=sp.read_bytes(),
                          headers={"Content-Type": "application/yaml"})
            scene_id = r.json()["id"] if r.status_code == 201 else None
        jobs: dict[str, int] = {}
        # One job done before the chaos starts: each worker's first numba compile (tens of seconds
        # on a loaded machine) must not be mistaken for a fault. Not counted in the report.
        warm = http.post(coords["coordA"][1] + "/v1/jobs", json={"scene": scene_id, "network": manifest,
                                                               "spp": 1, "tile_size": 8}).json()["id"]
        wait_until(lambda: http.get(f"{coords['coordA'][1]}/v1/jobs/{warm}").json()["state"] in TERMINAL, 600,
                   "the warm-up job", poll=0.5)
        say(f"warm-up job {http.get(coords['coordA'][1] + '/v1/jobs/' + warm).json()['state']}")
        t_chaos = time.monotonic()
        duration = a.minutes * 60
        chaos = sorted([("coordinator", 0.4 * duration), ("redis", 0.6 * duration)]
                       + [("worker", rnd.uniform(0.1, 0.9) * duration) for _ in range(max(2, int(a.minutes * 2)))],
                       key=lambda c: c[1])
        next_submit = 0.0
        while time.monotonic() - t_chaos < duration:
            now = time.monotonic() - t_chaos
            while chaos and chaos[0][1] <= now:
                kind, _ = chaos.pop(0)
                if kind == "worker":
                    victim = rnd.choice([p for p in lightops if p.poll() is None])
                    victim.kill()
                    lightops.append(start_worker())
                    say(f"kill -9 {victim.name}; started {lightops[-1].name}")
                elif kind == "coordinator":
                    p, _ = coords.pop("coordA")
                    os.killpg(p.pid, signal.SIGKILL)
                    start_coord("coordA")
                    say(f"kill -9 {p.name}; started {coords['coordA'][0].name}")
                else:
                    srv.kill()
                    say("kill -9 redis-server (AOF on)")
                    time.sleep(1.0)
                    srv.start()
                    peaks.watch("redis", srv.proc.pid)
                    say("redis-server started again on its AOF")
            if now >= next_submit:
                seed = rnd.choice(seeds)
                url = rnd.choice([u for _, u in coords.values()])
                try:
                    r = http.post(url + "/v1/jobs", json={"scene": scene_id, "network": manifest, "spp": a.spp,
                                                         "seed": seed, "tile_size": 8})
                    if r.status_code == 202:
                        jobs[r.json()["id"]] = seed
                    else:
                        say(f"submit: {r.status_code} {r.text[:120]}")
                except httpx.HTTPError as exc:
                    say(f"submit: {type(exc).__name__}")
                next_submit = now + a.every
            time.sleep(0.1)
        say(f"submitted {len(jobs)} jobs; waiting for them")
        states: dict[str, dict] = {}
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            url = coords["coordB"][1]
            try:
                states = {j: http.get(f"{url}/v1/jobs/{j}").json() for j in jobs}
            except (httpx.HTTPError, ValueError):
                time.sleep(1)
                continue
            if all(s.get("state") in TERMINAL for s in states.values()):
                break
            time.sleep(1)
        refs = {seed: embedded(sp, manifest, a.spp, seed, tile=8)[0] for seed in set(jobs.values())}
        identical, differ = 0, []
        for jid, seed in jobs.items():
            if states.get(jid, {}).get("state") != "done":
                continue
            img, _ = exr_from(http.get(f"{coords['coordB'][1]}/v1/jobs/{jid}/image.exr").content, work)
            if np.array_equal(img, refs[seed]):
                identical += 1
            else:
                differ.append(jid)
        time.sleep(3)
        redis_after = int(srv.client().info("memory")["used_memory"])
        by_state: dict[str, int] = {}
        for s in states.values():
            by_state[s.get("state", "?")] = by_state.get(s.get("state", "?"), 0) + 1
        report = {"minutes": a.minutes, "jobs_submitted": len(jobs), "jobs_by_state": by_state,
                  "images_identical": identical, "images_differ": differ,
                  "failed": {j: s.get("reason") for j, s in states.items() if s.get("state") != "done"},
                  "events": events, "peak_rss_mb": {k: round(v) for k, v in sorted(peaks.peak_mb.items())},
                  "redis_used_memory_mb": {"before": round(redis_before / 2**20, 1),
                                           "after": round(redis_after / 2**20, 1)}}
        http.close()
    print(json.dumps(report, indent=2))
    if a.json:
        a.json.write_text(json.dumps(report, indent=2))
    ok = report["jobs_by_state"].get("done", 0) == len(jobs) and not differ
    return 0 if ok else 1


def _ready(url: str) -> bool:
    try:
        return httpx.get(url + "/readyz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


if __name__ == "__main__":
    sys.exit(main())
