"""What distribution costs: CPU seconds per frame of the whole cluster against embedded on one thread.

    .venv/bin/python bench/cluster_cpu.py [--size 256] [--spp 64] [--networks pathtrace gi] [--repeat 1] [--groups]

Cornell box, one ``lightnet serve lightop`` worker process, the renderer in this process (the
coordinator's in-process renderer, ``--renderer-threads`` tile threads, default 1). CPU is read
from ``/proc/<pid>/stat`` (utime + stime) for every process of the cluster: this process (client:
coordinator + renderer + client half-wrappers), the worker, and redis-server, over the frame alone
(setup excluded), idle polling included. Embedded runs first in this process, single-threaded.

Networks: ``pathtrace`` with its node placed on the cluster, and ``gi`` with direct, caustics,
global and indirect placed on the cluster (gather and total stay with the renderer; the worker's
indirect calls direct, caustics and global through Redis, nested). With ``--groups`` each network
of cluster_common.GROUPED also runs grouped (row ``gi+group``: direct, caustics, global, gather and
indirect in one collocation group on the worker, so only the renderer's calls cross Redis). The
images must be identical.
Target: cluster / embedded <= 1.15 for both.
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

from lightnet.distribution.link import connect  # noqa: E402
from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402
from cluster_common import GROUPED, cpu_seconds, placed, proc_cpu, scene_copy  # noqa: E402

GROUPED_SUFFIX = "+group"


def cluster_variant(row: str):
    """The network with the nodes of cluster_common.PLACED on the cluster, one replica each (row
    ``NAME+group``: those of GROUPED, in their groups)."""
    name = row.removesuffix(GROUPED_SUFFIX)
    grouped = row != name
    return placed(name, 1, f"{name}-cluster{'-grouped' if grouped else ''}", grouped=grouped)


def embedded(sp: Path, name: str, st: RenderSettings) -> tuple[float, float, np.ndarray, float]:
    """(CPU s, wall s, image, CPU s of the lighting) of one embedded frame."""
    scene = load_scene(sp)
    net = build_network(load_manifest(name), scene, seed=st.seed)
    net.setup()
    rend = Renderer(scene, net, st)
    # The lighting's share (the network's output, timed on the calling thread), so the cluster's
    # overhead can be told apart: client - renderer, worker - lighting.
    op, lighting = net.output, [0.0]
    compute = op.compute

    def timed(requests):
        t = time.thread_time()
        try:
            return compute(requests)
        finally:
            lighting[0] += time.thread_time() - t
    op.compute = timed
    c0, t0 = proc_cpu(os.getpid()), time.perf_counter()
    img = rend.render().image
    cpu, wall = proc_cpu(os.getpid()) - c0, time.perf_counter() - t0
    net.close()
    return cpu, wall, img, lighting[0]


def commandstats(r) -> dict[str, tuple[int, int]]:
    return {k[8:]: (int(v["calls"]), int(v["usec"])) for k, v in r.info("commandstats").items()}


def on_cluster(c: LocalCluster, sp: Path, name: str, st: RenderSettings, opts: ClusterOptions) -> dict:
    r = connect(c.url)
    coord = FrameDispatcher(c.url, opts, local_renderer=True)
    # The setup too: gi's irradiance pre-pass asks its gather (and so direct, caustics, global) in
    # setup, and that is where a collocation group keeps calls off Redis; the frame only reads the cache.
    setup0, snet0, st0 = cpu_seconds(c), r.info("stats"), time.perf_counter()
    s = coord.open(sp, cluster_variant(name), st)
    try:
        s.wait_ready()
        setup_wall = time.perf_counter() - st0
        before = cpu_seconds(c)
        snet1 = r.info("stats")
        cs0 = commandstats(r)
        net0 = r.info("stats")
        t0 = time.perf_counter()
        res = s.render_frame()
        wall = time.perf_counter() - t0
        after = cpu_seconds(c)
        cs1 = commandstats(r)
        net1 = r.info("stats")
    finally:
        s.close()
    cmds = {k: (v[0] - cs0.get(k, (0, 0))[0], v[1] - cs0.get(k, (0, 0))[1]) for k, v in cs1.items()}
    moved = sum(net1[k] - net0[k] for k in ("total_net_input_bytes", "total_net_output_bytes"))
    smoved = sum(snet1[k] - snet0[k] for k in ("total_net_input_bytes", "total_net_output_bytes"))
    scpu = {k: before[k] - setup0[k] for k in before}
    cpu = {k: after[k] - before[k] for k in before}
    cpu = {"client": cpu["client"], "worker": sum(v for k, v in cpu.items() if k.startswith("w")),
           "redis": cpu["redis"]}   # "worker": every worker process (spares poll too)
    return {"cpu": cpu, "wall": wall, "image": res.image,
            "requests": res.requests, "commands": {k: v for k, v in cmds.items() if v[0] > 0}, "bytes": moved,
            "setup": {"wall": setup_wall, "bytes": smoved, "cpu": sum(scpu.values()),
                      "worker": sum(v for k, v in scpu.items() if k.startswith("w"))}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--networks", nargs="+", default=["pathtrace", "gi"])
    ap.add_argument("--repeat", type=int, default=1, help="frames per configuration; the least CPU counts")
    ap.add_argument("--renderer-threads", type=int, default=1)
    ap.add_argument("--options", default="{}", help="cluster options as JSON, e.g. '{\"max_requests\": 16384}'")
    ap.add_argument("--commandstats", action="store_true", help="print Redis commands per frame")
    ap.add_argument("--cluster-only", action="store_true", help="skip embedded (for profiling the cluster)")
    ap.add_argument("--groups", action="store_true",
                    help="also run each network of cluster_common.GROUPED with its collocation groups")
    a = ap.parse_args()
    import json
    opts = ClusterOptions.from_dict(json.loads(a.options))
    sp = scene_copy(a.size)
    names = [n for name in a.networks for n in [name] + ([name + GROUPED_SUFFIX] if a.groups and name in GROUPED else [])]
    rows = [{"name": name, "embedded": None, "cluster": None} for name in names]
    # Rounds interleave embedded and cluster frames, so a change in the machine's load (CPU seconds
    # grow on a contended machine too) hits both alike; the least CPU of each configuration counts.
    with LocalCluster(workers=1) as c:
        for _ in range(a.repeat):
            for row in rows:
                if not a.cluster_only:
                    e = embedded(sp, row["name"].removesuffix(GROUPED_SUFFIX),
                                 RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=1))
                    row["embedded"] = e if row["embedded"] is None or e[0] < row["embedded"][0] else row["embedded"]
                st = RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=a.renderer_threads)
                got = on_cluster(c, sp, row["name"], st, opts)
                if row["cluster"] is None or sum(got["cpu"].values()) < sum(row["cluster"]["cpu"].values()):
                    row["cluster"] = got
    for row in rows:
        row["embedded"] = row["embedded"] or (float("nan"), float("nan"), np.zeros(1), float("nan"))
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"\ncluster CPU: Cornell box {a.size}x{a.size}, {a.spp} spp, 1 lightop worker, renderer "
          f"{a.renderer_threads} thread(s), bundles of {opts.max_requests}, W={opts.window}, "
          f"{os.cpu_count()} cores, load {load:.1f}; CPU seconds of the frame (least of {a.repeat})\n")
    hdr = (f"{'network':12s}{'embedded 1t':>12s}{'client':>9s}{'worker':>9s}{'redis':>9s}{'cluster':>9s}"
           f"{'ratio':>7s}{'wall emb':>10s}{'wall clu':>10s}{'bundles':>9s}{'MB':>8s}{'max rel diff':>14s}")
    print(hdr)
    for row in rows:
        ecpu, ewall, eimg, _ = row["embedded"]
        cl = row["cluster"]
        tot = sum(cl["cpu"].values())
        bundles = cl["commands"].get("xadd", (0, 0))[0]
        diff = float((np.abs(cl["image"] - eimg) / np.maximum(np.maximum(np.abs(cl["image"]), np.abs(eimg)), 1e-6)).max())
        print(f"{row['name']:12s}{ecpu:12.2f}{cl['cpu']['client']:9.2f}{cl['cpu']['worker']:9.2f}"
              f"{cl['cpu']['redis']:9.2f}{tot:9.2f}{tot / ecpu:7.2f}{ewall:10.2f}{cl['wall']:10.2f}"
              f"{bundles:9d}{cl['bytes'] / 1e6:8.1f}{diff:14.2e}")
    print("\nsetup (open to sync point 2; scene upload, photon maps, the irradiance pre-pass; least-CPU round):")
    print(f"{'network':12s}{'wall s':>9s}{'CPU s':>9s}{'worker':>9s}{'MB':>8s}")
    for row in rows:
        su = row["cluster"]["setup"]
        print(f"{row['name']:12s}{su['wall']:9.2f}{su['cpu']:9.2f}{su['worker']:9.2f}{su['bytes'] / 1e6:8.1f}")
    print("\nwhere the cluster's extra CPU goes (embedded split into renderer and lighting, timed on its thread):")
    for row in rows:
        ecpu, _, _, light = row["embedded"]
        cl = row["cluster"]["cpu"]
        print(f"  {row['name']:10s} embedded: renderer {ecpu - light:.2f} + lighting {light:.2f};  cluster extra: "
              f"client {cl['client'] - (ecpu - light):+.2f}, worker {cl['worker'] - light:+.2f}, "
              f"redis {cl['redis']:+.2f}")
    print("\n(bundles: XADDs in Redis during the frame, requests and replies and tiles; target ratio <= 1.15;"
          " images must agree: max rel diff 0)")
    if a.commandstats:
        for row in rows:
            print(f"\nRedis commands during the {row['name']} frame (calls, CPU ms inside Redis):")
            for k, (n, us) in sorted(row["cluster"]["commands"].items(), key=lambda kv: -kv[1][1]):
                print(f"  {k:14s}{n:8d}{us / 1e3:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
