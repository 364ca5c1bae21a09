"""Each node's measured cost (cluster/cost_model.py) for a preset on the Cornell box.

    .venv/bin/python bench/cost_model.py [--network gi] [--size 48] [--spp 2] [--workers 2] [--frames 2]

Starts a redis-server and ``--workers`` ``lightnet serve lightop`` workers, places every node of the
preset on the cluster and renders ``--frames`` frames in one session; after each, one row per node
from the session's stats, that frame's share (the counters are cumulative; the first frame's first
bundles pay numba's compile in fresh workers, so the second frame is the steady cost). docs/distribution.md, "The cost model".
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import yaml

from lightnet.cluster import cost_model
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import RedisServer, Workers
from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.options import ClusterOptions
from lightnet.network import parse_manifest
from lightnet.render import RenderSettings

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--network", default="gi")
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--spp", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--frames", type=int, default=2)
    a = ap.parse_args()
    doc = yaml.safe_load((REPO / "networks" / f"{a.network}.yaml").read_text())
    doc["nodes"] = {n: {**nd, "placement": "cluster"} for n, nd in doc["nodes"].items()}
    m = parse_manifest(doc, source=a.network)
    tmp = Path(tempfile.mkdtemp(prefix="lightnet-cost-"))
    scene = yaml.safe_load((REPO / "examples" / "cornell-box" / "scene.yaml").read_text())
    scene["camera"]["width"] = scene["camera"]["height"] = a.size
    sp = tmp / "scene.yaml"
    sp.write_text(yaml.safe_dump(scene))
    print(f"# {a.network}, Cornell box {a.size}x{a.size}, {a.spp} spp, {a.workers} workers, "
          f"load average {os.getloadavg()[0]:.1f}")
    with RedisServer(tmp) as rs:
        w = Workers(rs.url, tmp)
        names = [w.start("lightop").name for _ in range(a.workers)]
        w.wait_alive(rs.client(), "lightop", names)
        try:
            coord = FrameDispatcher(rs.url, ClusterOptions(ready_timeout=600, reply_timeout=600))
            s = coord.open(sp, m, RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=2))
            try:
                s.wait_ready()
                prev: dict[str, cost_model.NodeCost] = {}
                for frame in range(a.frames):
                    t0 = time.perf_counter()
                    s.render_frame()
                    wall = time.perf_counter() - t0
                    time.sleep(0.6)   # workers publish every 0.2 s: the frame's last counts are in
                    now = cost_model.node_costs(rs.client().hgetall(SessionKeys(s.sid).stats), m)
                    print(f"\nframe {frame + 1}: {wall:.2f} s (this frame's requests, CPU and bytes; setup: the session's)")
                    print("| node | requests | CPU us/request | setup s wall / CPU | B/request in / out | "
                          "wire B/request in | memory MiB |")
                    print("|---|---|---|---|---|---|---|")
                    for n, c in now.items():
                        p = prev.get(n, cost_model.NodeCost())
                        req = c.requests - p.requests
                        per = (lambda x: x / req) if req else (lambda x: 0.0)
                        print(f"| {n} | {req} | {per(c.cpu_s - p.cpu_s) * 1e6:.2f} | {c.setup_s:.2f} / "
                              f"{c.setup_cpu_s:.2f} | {per(c.bytes_in - p.bytes_in):.1f} / {per(c.bytes_out - p.bytes_out):.1f}"
                              f" | {per(c.wire_in - p.wire_in):.1f} | {c.memory_bytes / 2 ** 20:.1f} |")
                    prev = now
            finally:
                s.close()
        finally:
            w.stop_all()


if __name__ == "__main__":
    main()
