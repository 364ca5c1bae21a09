"""Collocated: the whole lighting network in each renderer service's process, frames spread by tiles.
How many such renderer services one Redis core feeds, beside the per-request placement of
bench/broker.py.

    .venv/bin/python bench/collocated.py [--size 256] [--spp 64] [--networks pathtrace gi] [--renderers 1]

The paper's collocation taken to the renderer: with every node ``placement: local`` (the stock
presets) and ``lightnet serve renderer`` services, a frame's tiles go through the tile stream and
each service renders its tiles with the network in its own process, so only tile requests and
tile results cross Redis, never a hit point. CPU is read from ``/proc`` for the renderer services
and redis-server over the frame alone (setup excluded: each renderer service builds the
network's setup itself, photon maps and the irradiance pre-pass included, which bench/cluster_cpu.py's
"setup" table prices for the per-request placement). The image must equal the embedded one.

renderer services one Redis core feeds = renderer services' CPU / Redis CPU for the same frame.
Compare with "workers one Redis feeds" of bench/broker.py (lighting placed on the cluster, every
hit point a request through Redis).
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

from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402
from lightnet.distribution.link import connect  # noqa: E402
from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from cluster_common import proc_cpu, scene_copy  # noqa: E402


def embedded(sp: Path, name: str, st: RenderSettings) -> tuple[float, np.ndarray]:
    """(CPU s, image) of one embedded frame on this process's thread."""
    scene = load_scene(sp)
    net = build_network(load_manifest(name), scene, seed=st.seed)
    net.setup()
    c0 = proc_cpu(os.getpid())
    img = Renderer(scene, net, st).render().image
    cpu = proc_cpu(os.getpid()) - c0
    net.close()
    return cpu, img


def collocated(c: LocalCluster, renderers: list, sp: Path, name: str, st: RenderSettings) -> dict:
    """One frame of the stock preset ``name`` rendered by the renderer services ``renderers``."""
    r = connect(c.url)
    s = FrameDispatcher(c.url, ClusterOptions(), local_renderer=False).open(sp, load_manifest(name), st)
    try:
        s.wait_ready()
        def cpu():
            return {"renderers": sum(proc_cpu(p.pid) for p in renderers), "redis": proc_cpu(c.redis.proc.pid),
                    "client": proc_cpu(os.getpid())}
        net0, c0, t0 = r.info("stats"), cpu(), time.perf_counter()
        res = s.render_frame()
        wall, c1, net1 = time.perf_counter() - t0, cpu(), r.info("stats")
    finally:
        s.close()
    moved = sum(net1[k] - net0[k] for k in ("total_net_input_bytes", "total_net_output_bytes"))
    return {"cpu": {k: c1[k] - c0[k] for k in c0}, "wall": wall, "image": res.image, "bytes": moved,
            "requests": res.requests}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--networks", nargs="+", default=["pathtrace", "gi"])
    ap.add_argument("--renderers", type=int, default=1, help="renderer services sharing the tile stream")
    a = ap.parse_args()
    if a.renderers < 1:
        print("lightnet: error: --renderers: expected 1 or more", file=sys.stderr)
        return 2
    sp = scene_copy(a.size)
    rows = []
    with LocalCluster(workers=0) as c:
        procs = [c.workers.start("renderer", "--threads", "1") for _ in range(a.renderers)]
        c.workers.wait_alive(c.redis.client(), "renderer", [p.name for p in procs])
        for name in a.networks:
            ecpu, eimg = embedded(sp, name, RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=1))
            got = collocated(c, procs, sp, name, RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=1))
            rows.append((name, ecpu, eimg, got))
    print(f"\ncollocated: Cornell box {a.size}x{a.size}, {a.spp} spp, the stock presets (every node local) in "
          f"{a.renderers} renderer service(s) of 1 thread, {os.cpu_count()} cores; CPU seconds of the frame\n")
    print(f"{'network':10s}{'embedded':>10s}{'renderers':>11s}{'redis':>8s}{'client':>8s}{'ratio':>7s}{'MB':>8s}"
          f"{'B/request':>11s}{'renderers one Redis core feeds':>32s}{'max rel diff':>14s}")
    for name, ecpu, eimg, got in rows:
        cpu = got["cpu"]
        tot = sum(cpu.values())
        diff = float((np.abs(got["image"] - eimg) / np.maximum(np.maximum(np.abs(got["image"]), np.abs(eimg)), 1e-6)).max())
        print(f"{name:10s}{ecpu:10.2f}{cpu['renderers']:11.2f}{cpu['redis']:8.2f}{cpu['client']:8.2f}"
              f"{tot / ecpu:7.2f}{got['bytes'] / 1e6:8.1f}{got['bytes'] / max(got['requests'], 1):11.2f}"
              f"{cpu['renderers'] / max(cpu['redis'], 1e-3):32.0f}{diff:14.2e}")
    print("\n(ratio: renderer services + Redis + this process (coordinator) over embedded on one thread; "
          "B/request: bytes through Redis per lighting request; images must agree: max rel diff 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
