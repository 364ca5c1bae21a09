"""Bundling, the paper's Table 1: the same frame with one request per bundle and one call in flight,
against default bundles (up to 8192 requests) and W = 3 in flight. Redis round trips, bytes moved,
wall time.

    .venv/bin/python bench/bundling.py [--size 48] [--spp 2] [--network direct]

One LightOp worker process, one renderer thread (in the coordinator). Round trips are counted by
Redis itself (INFO commandstats): every XADD of a request bundle is one remote call, answered by
one XADD of its reply. The paper: 210 against 128,070 calls, 66% of the time. Target: >= 20x faster.
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))

from lightnet.distribution.link import connect  # noqa: E402
from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import load_manifest, parse_manifest  # noqa: E402
from lightnet.render import RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402


def stats(r) -> dict:
    cs = r.info("commandstats")
    st = r.info("stats")
    return {"xadd": cs.get("cmdstat_xadd", {}).get("calls", 0),
            "commands": sum(v["calls"] for v in cs.values()),
            "bytes": st["total_net_input_bytes"] + st["total_net_output_bytes"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--spp", type=int, default=2)
    ap.add_argument("--network", default="direct")
    a = ap.parse_args()
    doc = yaml.safe_load((REPO / "examples" / "cornell-box" / "scene.yaml").read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = a.size
    sp = Path(tempfile.mkdtemp()) / "scene.yaml"
    sp.write_text(yaml.safe_dump(doc))
    scene = load_scene(sp)
    base = load_manifest(a.network)
    raw = copy.deepcopy(base.raw)
    for nd in raw["nodes"].values():
        nd["placement"], nd["replicas"] = "cluster", 1
    m = parse_manifest(raw)
    st = RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=1)
    configs = {"1 request/bundle, W=1": ClusterOptions(max_requests=1, max_wait=0.0, window=1, preferred=1),
               "default bundles, W=3": ClusterOptions()}
    rows = {}
    with LocalCluster(workers=1) as c:
        r = connect(c.url)
        for name, opts in configs.items():
            coord = FrameDispatcher(c.url, opts, local_renderer=True)
            s = coord.open(coord.store(sp, scene), m, st)
            try:
                s.wait_ready()
                s.render_frame()                       # warm-up: JIT caches, connections
                before = stats(r)
                res = s.render_frame()
                after = stats(r)
            finally:
                s.close()
            n_tiles = (-(-a.size // st.tile_size)) ** 2
            calls = (after["xadd"] - before["xadd"] - 2 * n_tiles) // 2   # minus tiles and tile results
            rows[name] = {"calls": calls, "commands": after["commands"] - before["commands"],
                          "MB": (after["bytes"] - before["bytes"]) / 1e6, "seconds": res.seconds,
                          "requests": res.requests}
    print(f"\nbundling: {a.network}, {a.size}x{a.size}, {a.spp} spp, {rows['default bundles, W=3']['requests']} "
          f"requests/frame, 1 worker, 1 renderer thread\n")
    print(f"{'':24s}{'remote calls':>14s}{'Redis commands':>16s}{'MB moved':>10s}{'render frame s':>16s}")
    for name, row in rows.items():
        print(f"{name:24s}{row['calls']:14d}{row['commands']:16d}{row['MB']:10.1f}{row['seconds']:16.3f}")
    one, dflt = rows["1 request/bundle, W=1"], rows["default bundles, W=3"]
    print(f"\ncalls: {one['calls']} against {dflt['calls']} ({one['calls'] / max(dflt['calls'], 1):.0f}x fewer); "
          f"time: {dflt['seconds'] / one['seconds'] * 100:.1f}% of the unbundled frame; "
          f"speed-up {one['seconds'] / dflt['seconds']:.1f}x (target >= 20x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
