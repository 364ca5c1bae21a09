"""Scaling, the paper's Table 2: embedded on one thread and on all threads, then 1 and 2 LightOp worker
processes over Redis, with the phase table (session setup, scene parsing, lighting setup, renderer
setup, render frame).

    .venv/bin/python bench/scaling.py [--size 128] [--spp 16] [--network pathtrace] [--repeat 3]

Cluster rows run the renderer (in the coordinator process) with 1 and with 2 tile threads: a tile
thread blocks while its bundles are out, so a second one overlaps camera rays with remote lighting.
Targets: 2 workers >= 1.8x one worker; 1 worker over Redis within 10% of embedded one thread.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))

from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import build_network, load_manifest, parse_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from lightnet.services.coordinator import Coordinator  # noqa: E402
from lightnet.services.local import LocalCluster  # noqa: E402

PHASES = ["session setup", "scene parsing", "lighting setup", "renderer setup", "render frame"]


def scene_copy(size: int) -> Path:
    doc = yaml.safe_load((REPO / "examples" / "cornell-box" / "scene.yaml").read_text())
    doc = copy.deepcopy(doc)
    doc["camera"]["width"] = doc["camera"]["height"] = size
    p = Path(tempfile.mkdtemp()) / "scene.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def placed(manifest, replicas: int):
    doc = copy.deepcopy(manifest.raw)
    doc["network"] = f"{manifest.name}-r{replicas}"
    for nd in doc["nodes"].values():
        nd["placement"], nd["replicas"] = "cluster", replicas
    return parse_manifest(doc)


def cpu_seconds(cluster) -> float:
    """CPU time used so far by this process and the cluster's processes (Redis, workers)."""
    total = time.process_time()
    tick = os.sysconf("SC_CLK_TCK")
    for p in cluster.procs:
        try:
            fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return total


class Embedded:
    """An in-process network and renderer, set up once; ``frame()`` renders and times one frame."""

    def __init__(self, sp: Path, m, st: RenderSettings):
        t = time.perf_counter()
        scene = load_scene(sp)
        t_scene = time.perf_counter() - t
        self.net = build_network(m, scene, seed=st.seed)
        t = time.perf_counter()
        self.net.setup()
        self.phases = {"scene parsing": t_scene, "lighting setup": time.perf_counter() - t}
        self.renderer = Renderer(scene, self.net, st)

    def frame(self):
        return self.renderer.render()

    def close(self) -> None:
        self.net.close()


class OnCluster:
    """A session on the cluster, set up once; ``frame()`` renders one frame in it."""

    def __init__(self, url: str, sp: Path, m, st: RenderSettings, **opts):
        coord = Coordinator(url, ClusterOptions(**opts), local_renderer=True)
        self.s = coord.open(load_scene(sp), m, st, sp)
        try:
            self.phases = dict(self.s.wait_ready())
        except BaseException:
            self.s.close()
            raise

    def frame(self):
        return self.s.render_frame()

    def close(self) -> None:
        self.s.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--network", default="pathtrace")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--redis", default=None, help="use this Redis instead of starting one")
    ap.add_argument("--photons", type=int, default=400_000, help="photon setup table (0: skip)")
    ap.add_argument("--max-requests", type=int, default=ClusterOptions.max_requests, help="requests per bundle")
    a = ap.parse_args()
    sp = scene_copy(a.size)
    base = load_manifest(a.network)
    cores = os.cpu_count() or 1

    def st(threads: int) -> RenderSettings:
        return RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=threads)
    pm = parse_manifest({"network": "photons", "output": "pm", "nodes": {"pm": {
        "op": "photonmap", "params": {"map": "global", "photons": max(a.photons, 1),
                                      "chunk_size": max(1, a.photons // 16), "setup_threads": 1}}}})
    photon_rows = {}
    runners = {}
    try:
        with LocalCluster(workers=2, url=a.redis) as c:
            if a.photons:   # setup only: photon shooting embedded on one thread, then over 1 and 2 replicas
                e = Embedded(sp, pm, st(1))
                photon_rows["embedded, 1 thread"] = e.phases
                e.close()
                for n in (1, 2):
                    o = OnCluster(c.url, sp, placed(pm, n), st(1))
                    photon_rows[f"Redis, {n} worker{'s' if n > 1 else ''}"] = o.phases
                    o.close()
            runners["embedded, 1 thread"] = Embedded(sp, base, st(1))
            runners[f"embedded, {cores} threads"] = Embedded(sp, base, st(cores))
            for n in (1, 2):
                for rt in (1, 2):
                    runners[f"Redis, {n} worker{'s' if n > 1 else ''}, r{rt}"] = OnCluster(
                        c.url, sp, placed(base, n), st(rt), max_requests=a.max_requests)
            for strategy in ("round-robin", "shared"):
                runners[f"Redis, 2 workers, r2, {strategy}"] = OnCluster(c.url, sp, placed(base, 2), st(2),
                                                                         strategy=strategy, max_requests=a.max_requests)
            # Rounds interleave the configurations, so a change in machine load hits them all alike.
            # CPU seconds (this process + workers + Redis) do not depend on what else the machine runs.
            best: dict[str, object] = {}
            cpu: dict[str, float] = {}
            for _ in range(a.repeat):
                for name, run in runners.items():
                    c0 = cpu_seconds(c)
                    f = run.frame()
                    used = cpu_seconds(c) - c0
                    cpu[name] = min(cpu.get(name, 1e9), used)
                    if name not in best or f.seconds < best[name].seconds:
                        best[name] = f
            for run in runners.values():
                run.close()
    finally:
        for run in runners.values():
            try:
                run.close()
            except Exception:
                pass
    rows = {name: {**runners[name].phases, "render frame": f.seconds, "requests": f.requests, "cpu": cpu[name]}
            for name, f in best.items()}
    print(f"\nscaling: {a.network}, {a.size}x{a.size}, {a.spp} spp, {rows['embedded, 1 thread']['requests']} "
          f"requests/frame, bundles of {a.max_requests}, {cores} cores, best of {a.repeat} interleaved rounds; "
          f"seconds\n")
    print(f"{'':36s}" + "".join(f"{p:>16s}" for p in PHASES) + f"{'speed-up':>10s}{'CPU s/frame':>13s}")
    ref = rows["embedded, 1 thread"]["render frame"]
    for name, row in rows.items():
        cells = "".join(f"{row[p]:16.3f}" if p in row else f"{'-':>16s}" for p in PHASES)
        print(f"{name:36s}{cells}{ref / row['render frame']:9.2f}x{row['cpu']:13.3f}")
    print("\n(rN: the renderer, in the coordinator process, runs N tile threads; a worker computes on one thread;"
          "\n the mux strategy is least-depth unless named)")
    for rt in (1, 2):
        one, two = rows[f"Redis, 1 worker, r{rt}"]["render frame"], rows[f"Redis, 2 workers, r{rt}"]["render frame"]
        print(f"renderer {rt} thread(s): 2 workers vs 1 worker {one / two:.2f}x (target >= 1.8x); "
              f"1 worker vs embedded 1 thread {one / ref:.3f} (target 0.90 .. 1.10)")
    e1, c1 = rows["embedded, 1 thread"]["cpu"], rows["Redis, 1 worker, r1"]["cpu"]
    print(f"CPU per frame, 1 worker over Redis vs embedded 1 thread: {c1 / e1:.3f} "
          f"(the distribution overhead, whatever the machine's load)")
    if photon_rows:
        print(f"\nphoton setup: photonmap (global), {a.photons} photons in 16 chunks fanned out over the replicas\n")
        print(f"{'':24s}{'lighting setup s':>18s}{'speed-up':>10s}")
        pref = photon_rows["embedded, 1 thread"]["lighting setup"]
        for name, row in photon_rows.items():
            print(f"{name:24s}{row['lighting setup']:18.3f}{pref / row['lighting setup']:9.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
