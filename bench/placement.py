"""``placement: auto`` against hand-written manifests on the same workers (issue 25, item 5).

    .venv/bin/python bench/placement.py [--networks gi photon-gi] [--workers 3] [--size 32] [--spp 1]
                                        [--scene PATH] [--frames 1]

One LocalCluster (a redis-server and ``--workers`` lightop workers) serves every variant of each
network, each in a session of its own, the same renderer threads:

* ``bad``: every node on the cluster, one replica each, one thread (the slowest node starved: it
  gets one worker while the others idle);
* ``hand: group``: every node in one collocation group, a replica on every worker (one Redis hop
  per request: the renderer's to the group);
* ``hand: split``: the photon maps, the direct light and the irradiance cache on the cluster with a
  replica on every worker, the combines local;
* ``auto``: the manifest with ``placement: auto``; first a probe session with the policy's default
  (no model yet, as a job's first frame), its measured cost model, then the timed session placed
  from that model (cluster/auto_placement.py).

Per variant: the session's setup (sync points 1 and 2) and the wall time of its ``--frames`` frames,
after one untimed warm-up session (numba's compile in fresh workers). Every image must be identical
(results do not depend on placement). docs/distribution.md, "Automatic placement".
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))

from lightnet.cluster import auto_placement, cost_model  # noqa: E402
from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402
from lightnet.distribution.keys import SessionKeys  # noqa: E402
from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import load_manifest, parse_manifest  # noqa: E402
from lightnet.render import RenderSettings  # noqa: E402
from cluster_common import scene_copy  # noqa: E402

COMBINES = {"combine"}


def variants(name: str, workers: int) -> dict[str, object]:
    base = copy.deepcopy(load_manifest(name).raw)
    out = {}

    def make(label: str, edit) -> None:
        doc = copy.deepcopy(base)
        doc["network"] = f"{name}-{label.replace(' ', '').replace(':', '-')}"
        edit(doc)
        out[label] = parse_manifest(doc, source=f"{name} ({label})")

    def bad(doc):
        for nd in doc["nodes"].values():
            nd.update(placement="cluster", replicas=1, threads=1)

    def group(doc):
        for nd in doc["nodes"].values():
            nd.update(placement="cluster", replicas=workers, group="lighting")

    def split(doc):
        for nd in doc["nodes"].values():
            if nd["op"] not in COMBINES:
                nd.update(placement="cluster", replicas=workers)

    def auto(doc):
        doc["placement"] = "auto"

    make("bad", bad)
    make("hand: group", group)
    make("hand: split", split)
    make("auto", auto)
    return out


def session(url: str, scene: Path, m, st: RenderSettings, frames: int, costs=None):
    """(setup s, frames' wall s, image, chosen placement, measured costs) of one session."""
    coord = FrameDispatcher(url, ClusterOptions(ready_timeout=900, reply_timeout=900), local_renderer=True)
    t0 = time.perf_counter()
    s = coord.open(scene, m, st, costs=costs)
    try:
        s.wait_ready()
        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        for _ in range(frames):
            res = s.render_frame()
        wall = time.perf_counter() - t1
        time.sleep(0.6)   # workers publish their counters every 0.2 s
        measured = cost_model.node_costs(coord.r.hgetall(SessionKeys(s.sid).stats), s.manifest)
        return setup, wall, res.image, s.chosen, measured
    finally:
        s.close()


def describe(m) -> str:
    parts = []
    for n, spec in m.nodes.items():
        if spec.placement == "cluster":
            parts.append(f"{n}:c{spec.replicas}" + (f"[{spec.group}]" if spec.group else ""))
        else:
            parts.append(f"{n}:L")
    return " ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--networks", nargs="+", default=["gi", "photon-gi"])
    ap.add_argument("--workers", type=int, default=3)
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--frames", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2, help="the renderer's tile threads")
    ap.add_argument("--scene", type=Path, help="a scene file instead of the Cornell box at --size")
    a = ap.parse_args()
    scene = a.scene or scene_copy(a.size)
    st = RenderSettings(spp=a.spp, seed=0, tile_size=16, threads=a.threads)
    print(f"# {scene}, {a.spp} spp, {a.workers} workers, {a.frames} frame(s) per session, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    with LocalCluster(workers=a.workers) as c:
        for name in a.networks:
            ms = variants(name, a.workers)
            session(c.url, scene, ms["hand: group"], st, 1)   # warm-up: numba's compile in the workers
            rows, images = [], {}
            for label, m in ms.items():
                costs, probe = None, ""
                if label == "auto":
                    ps, pw, img, chosen, costs = session(c.url, scene, m, st, a.frames)
                    images["auto (probe)"] = img
                    probe = f"probe (default) {ps:.2f} + {pw:.2f} s"
                setup, wall, img, chosen, _ = session(c.url, scene, m, st, a.frames, costs)
                images[label] = img
                shown = auto_placement.apply(m, chosen) if chosen else m
                rows.append((label, setup, wall, describe(shown), probe))
            ref = images["bad"]
            same = all(np.array_equal(ref, v) for v in images.values())
            print(f"\n## {name}: images identical in all variants: {same}")
            print("| variant | setup s | frame(s) s | setup + frames s | placement (c: cluster replicas, L: local) |")
            print("|---|---:|---:|---:|---|")
            for label, setup, wall, desc, probe in rows:
                print(f"| {label} | {setup:.2f} | {wall:.2f} | {setup + wall:.2f} | {desc}"
                      f"{' (' + probe + ')' if probe else ''} |")
            tot = {label: setup + wall for label, setup, wall, _, _ in rows}
            best = min(tot["hand: group"], tot["hand: split"])
            print(f"\nauto / best hand-written: {tot['auto'] / best:.2f}; bad / auto: {tot['bad'] / tot['auto']:.2f}")


if __name__ == "__main__":
    main()
