"""Scaling, the paper's Table 2: embedded on one thread, then the network on 1, 2, 4, ... LightOp
workers over Redis, with the phase table (session setup, scene parsing, lighting setup, renderer
setup, render frame), speed-up and efficiency; then what the measured serial parts allow.

    .venv/bin/python bench/scaling.py [--workers 1,2,4,8,14] [--networks pathtrace gi] [--size 128]
                                      [--spp 16] [--repeat 1] [--renderer-threads 2] [--renderers 0]

Each node placed on the cluster gets as many replicas as there are workers (gi: direct, caustics,
global and indirect; gather and total stay with the renderer). The renderer runs in this process
(the coordinator's in-process renderer) with ``--renderer-threads`` tile threads (and two tiles in
progress per thread, overlap.py); with ``--renderers R`` the frame is rendered by R ``lightnet serve
renderer`` processes instead (each with ``--renderer-threads``), which share the tile stream. Speed-up = embedded render frame / cluster render frame;
efficiency = speed-up / workers. Targets (docs/performance.md): 8 workers >= 7x one worker.

Projection: CPU seconds per frame of each process are read from /proc (this process = renderer,
coordinator and client half-wrappers; the workers; redis-server). The workers' part divides over
the workers; the renderer process and Redis (one core each) do not. On a machine with fewer cores
than processes the measured wall times say little, so the table ends with the speed-up that the
measured parts allow at 8, 64 and 256 workers, labelled as a projection:
  overlapped  frame >= max(workers' CPU / n, renderer CPU, Redis CPU)   (perfect pipelining)
  serial      frame  = workers' CPU / n + renderer CPU + Redis CPU      (no overlap at all)
and, since renderer services scale out like workers (one tile stream, a consumer group), the
worker count past which Redis, not the renderers, is the bound: n = workers' CPU / Redis CPU, with
at least renderers' CPU / Redis CPU renderer services (each renderer and Redis one core).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))

from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402
from cluster_common import placed, proc_cpu, scene_copy  # noqa: E402

PHASES = ["session setup", "scene parsing", "lighting setup", "renderer setup", "render frame"]


def placed_on(name: str, replicas: int):
    return placed(name, replicas, f"{name}-r{replicas}")


def embedded(sp: Path, name: str, st: RenderSettings) -> dict:
    t = time.perf_counter()
    scene = load_scene(sp)
    parse = time.perf_counter() - t
    net = build_network(load_manifest(name), scene, seed=st.seed)
    t = time.perf_counter()
    net.setup()
    setup = time.perf_counter() - t
    rend = Renderer(scene, net, st)
    c0 = proc_cpu(os.getpid())
    f = rend.render()
    cpu = proc_cpu(os.getpid()) - c0
    net.close()
    return {"scene parsing": parse, "lighting setup": setup, "render frame": f.seconds, "requests": f.requests,
            "cpu": {"client": cpu}}


def process_cpu(c: LocalCluster) -> dict[str, float]:
    """CPU seconds so far of this process ("client"), redis-server ("redis"), the LightOp workers
    ("workers") and the renderer services ("renderers"), the last two summed over their processes."""
    out = {"client": proc_cpu(os.getpid()), "redis": proc_cpu(c.redis.proc.pid), "workers": 0.0, "renderers": 0.0}
    for p in c.workers.procs:
        out["renderers" if p.name.startswith("renderer") else "workers"] += proc_cpu(p.pid)
    return out


def on_cluster(c: LocalCluster, sp: Path, name: str, n: int, st: RenderSettings, opts: ClusterOptions,
               renderers: int = 0) -> dict:
    """One frame with ``n`` replicas per cluster node; rendered in this process, or by the
    ``renderers`` renderer services when there are any."""
    s = FrameDispatcher(c.url, opts, local_renderer=not renderers).open(sp, placed_on(name, n), st)
    try:
        row = dict(s.wait_ready())
        c0 = process_cpu(c)
        f = s.render_frame()
        c1 = process_cpu(c)
    finally:
        s.close()
    row.update({"render frame": f.seconds, "requests": f.requests, "cpu": {k: c1[k] - c0[k] for k in c0}})
    return row


def start_renderers(c: LocalCluster, count: int, threads: int) -> None:
    """``count`` renderer services on the cluster, each with ``threads`` tile threads, alive."""
    names = [c.workers.start("renderer", "--threads", str(threads)).name for _ in range(count)]
    c.workers.wait_alive(c.redis.client(), "renderer", names)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts, e.g. 1,2,4,8,14")
    ap.add_argument("--networks", nargs="+", default=["pathtrace", "gi"])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=1, help="frames per configuration (the fastest counts)")
    ap.add_argument("--renderer-threads", type=int, default=2)
    ap.add_argument("--renderers", type=int, default=0,
                    help="renderer services per frame (0: the coordinator's in-process renderer)")
    ap.add_argument("--strategy", default="least-depth")
    ap.add_argument("--max-requests", type=int, default=ClusterOptions.max_requests, help="requests per bundle")
    a = ap.parse_args()
    counts = sorted({int(x) for x in a.workers.split(",") if x.strip()})
    if not counts or counts[0] < 1:
        print("lightnet: error: --workers: expected positive integers like 1,2,4", file=sys.stderr)
        return 2
    opts = ClusterOptions(max_requests=a.max_requests, preferred=a.max_requests, strategy=a.strategy)
    sp = scene_copy(a.size)
    cores = os.cpu_count() or 1
    results: dict[str, dict[str, dict]] = {net: {} for net in a.networks}
    if a.renderers < 0:
        print("lightnet: error: --renderers: expected 0 or more", file=sys.stderr)
        return 2
    with LocalCluster(workers=max(counts)) as c:
        if a.renderers:
            start_renderers(c, a.renderers, a.renderer_threads)
        for _ in range(a.repeat):   # rounds interleave configurations: load changes hit them alike
            for net in a.networks:
                rows = results[net]
                runs = {"embedded, 1 thread": lambda: embedded(sp, net, RenderSettings(spp=a.spp, seed=0, threads=1))}
                for n in counts:
                    st = RenderSettings(spp=a.spp, seed=0, threads=a.renderer_threads)
                    runs[f"Redis, {n} worker{'s' if n > 1 else ''}"] = (
                        lambda n=n, st=st: on_cluster(c, sp, net, n, st, opts, a.renderers))
                for label, run in runs.items():
                    got = run()
                    if label not in rows or got["render frame"] < rows[label]["render frame"]:
                        rows[label] = got
    for net, rows in results.items():
        ref = rows["embedded, 1 thread"]
        one = rows[f"Redis, {counts[0]} worker{'s' if counts[0] > 1 else ''}"]
        print(f"\nscaling: {net}, Cornell box {a.size}x{a.size}, {a.spp} spp, {ref['requests']} requests/frame, "
              f"bundles of {a.max_requests}, "
              f"{f'{a.renderers} renderer service(s)' if a.renderers else 'in-process renderer'} with "
              f"{a.renderer_threads} thread(s), {cores} cores, "
              f"load {os.getloadavg()[0]:.1f}, best of {a.repeat}; seconds\n")
        print(f"{'':22s}" + "".join(f"{p:>15s}" for p in PHASES) + f"{'speed-up':>10s}{'vs 1 worker':>12s}"
              f"{'efficiency':>11s}{'CPU s/frame':>12s}")
        for label, row in rows.items():
            n = int(label.split()[1]) if label.startswith("Redis") else 1
            cells = "".join(f"{row[p]:15.3f}" if p in row else f"{'-':>15s}" for p in PHASES)
            su = ref["render frame"] / row["render frame"]
            vs1 = one["render frame"] / row["render frame"] if label.startswith("Redis") else float("nan")
            print(f"{label:22s}{cells}{su:9.2f}x{vs1:11.2f}x{su / n:11.2f}{sum(row['cpu'].values()):12.3f}")
        # The projection from the measured CPU of the 1-worker frame. The renderer's part is this
        # process's (coordinator, in-process renderer, client half-wrappers) plus the renderer
        # services', if any.
        cpu1 = one["cpu"]
        w, cl, rd = cpu1["workers"], cpu1["client"] + cpu1.get("renderers", 0.0), cpu1["redis"]
        base = ref["cpu"]["client"]
        print(f"\n  CPU per frame with {counts[0]} worker(s): workers {w:.3f} s, renderer process {cl:.3f} s, "
              f"Redis {rd:.3f} s; embedded 1 thread {base:.3f} s")
        print("  PROJECTION (not measured: the speed-up over embedded 1 thread that these parts allow)")
        print(f"  {'workers':>9s}{'overlapped':>12s}{'serial':>9s}{'efficiency':>12s}   limited by")
        for n in (8, 64, 256):
            # The renderers' CPU divides over the renderer services of this run (at least the one process).
            per_r = cl / max(1, a.renderers)
            over = max(w / n, per_r, rd)
            lim = "workers" if over == w / n else ("renderer process" if over == per_r else "Redis")
            print(f"  {n:9d}{base / over:11.1f}x{base / (w / n + per_r + rd):8.1f}x{base / over / n:12.2f}   {lim}")
        # Past one Redis (a Redis Cluster's masters share the work streams, docs/deploy.md) and with
        # as many renderer services as keep up: the bound is then the workers' own CPU per frame.
        print(f"  {'workers':>9s}{'masters':>9s}{'renderers':>11s}{'overlapped':>12s}{'efficiency':>12s}   limited by")
        for n in (64, 256):
            for m in (1, 3, 6):
                k = max(1, int(np.ceil(cl / max(w / n, 1e-9))))   # renderer services so they are not the bound
                over = max(w / n, cl / k, rd / m)
                lim = "workers" if over == w / n else ("renderers" if over == cl / k else "Redis")
                print(f"  {n:9d}{m:9d}{k:11d}{base / over:11.1f}x{base / over / n:12.2f}   {lim}")
        # Renderer services scale out as workers do: past how many workers does Redis bound the frame?
        n_redis = w / rd if rd > 0 else float("inf")
        r_needed = cl / rd if rd > 0 else float("inf")
        print(f"  with renderer services: Redis, not the renderers, is the bound from about {n_redis:.0f} workers "
              f"on (workers' CPU / Redis CPU), given at least {max(1, round(r_needed + 0.5))} renderer "
              f"services (renderers' CPU / Redis CPU = {r_needed:.1f}); there one Redis core allows "
              f"{base / rd:.1f}x over embedded")
    print("\n(speed-up: over embedded on one thread; vs 1 worker: over the cluster's first row; efficiency = "
          "speed-up / workers.\n On this machine the workers, the renderer and Redis share "
          f"{cores} cores: wall times beyond {cores} processes measure the machine, not the design.)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
