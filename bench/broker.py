"""Broker ceiling: bundles/s and requests/s one Redis sustains on loopback at the default bundle size,
and so how many LightOp workers one Redis can feed.

    .venv/bin/python bench/broker.py [--seconds 5] [--workers 1 2] [--threads 2]
    .venv/bin/python bench/broker.py --cluster [--masters 1 3] [--workers 3]   # a Redis Cluster

Workers host a ``null`` op (zeros, no compute), so only the transport is measured: encode, XADD,
XREADGROUP, reply, XACK/XDEL, XREAD, decode. On a small machine the Python clients and workers
saturate before Redis does, so the ceiling is extrapolated from the CPU Redis itself used:
ceiling = bundles/s / (Redis CPU seconds per second).

``--cluster``: the same null-op transport on a Redis Cluster (no replicas) of each ``--masters``
count, started on loopback ports (tests/helpers/redis_cluster.py). The work and reply streams spread
over the masters by hash tag (docs/architecture.md), so the ceiling is set by the busiest master:
ceiling = bundles/s / (the busiest master's CPU seconds per second).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(REPO / "shared"))

from lightnet.lighting.bundle import RequestBundle  # noqa: E402
from lightnet.lighting.facade import LightOp  # noqa: E402
from lightnet.lighting.registry import register  # noqa: E402


@register("null")
class NullOp(LightOp):
    """No light at all: the transport alone."""

    def compute(self, requests):
        return np.zeros((len(requests), 3))


def main() -> int:
    from lightnet.distribution.link import connect
    from lightnet.distribution.options import ClusterOptions
    from lightnet.render import RenderSettings
    from lightnet.scene import load_scene
    from lightnet.cluster.local import LocalCluster
    from cluster_common import cpu_seconds
    from cluster_cpu import on_cluster, scene_copy

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--threads", type=int, default=2, help="client threads calling compute")
    ap.add_argument("--networks", nargs="*", default=["pathtrace", "gi"], help="real networks to measure")
    ap.add_argument("--size", type=int, default=128, help="image size of the real-network frames")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--cluster", action="store_true", help="measure a Redis Cluster of each --masters count instead")
    ap.add_argument("--masters", type=int, nargs="+", default=[1, 3], help="with --cluster: masters per cluster")
    a = ap.parse_args()
    opts = ClusterOptions()
    n = opts.max_requests
    doc = yaml.safe_load((REPO / "examples" / "cornell-box" / "scene.yaml").read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = 64
    sp = Path(tempfile.mkdtemp()) / "scene.yaml"
    sp.write_text(yaml.safe_dump(doc))
    scene = load_scene(sp)
    g = np.random.default_rng(0)
    def unit(v):
        return v / np.linalg.norm(v, axis=1, keepdims=True)
    # Points inside the scene's box: the host refuses requests off the scene (RequestBundle.problems).
    b = RequestBundle(g.uniform(-0.9, 0.9, size=(n, 3)), unit(g.normal(size=(n, 3))), unit(g.normal(size=(n, 3))),
                      np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))
    os.environ["PYTHONPATH"] = os.pathsep.join([str(BENCH), str(REPO / "shared"), os.environ.get("PYTHONPATH", "")])
    cpu_scene = scene_copy(a.size)
    rows: list = []
    if a.cluster:
        return _cluster_main(a, opts, sp, scene, b, n)
    with LocalCluster(workers=max(a.workers), extra_args=["--import", "broker"]) as c:
        r = connect(c.url)
        for k in a.workers:
            rows.append(_null_op(c.url, r, k, a, opts, sp, scene, b, lambda: _cpu(cpu_seconds(c))))
        # Real networks: one frame each on one worker; the worker's CPU per Redis CPU is how many such
        # workers one Redis core keeps busy (both scale with the bundles moved).
        fed = {}
        for name in a.networks:
            got = on_cluster(c, cpu_scene, name, RenderSettings(spp=a.spp, seed=0, tile_size=32, threads=1), opts)
            fed[name] = (got["requests"], got["cpu"]["worker"], got["cpu"]["redis"],
                         got["commands"].get("xadd", (0, 0))[0], got["cpu"]["client"])
    print(f"\nbroker: null op, {n} requests per bundle ({n * 88 / 1e3:.0f} kB out, {n * 24 / 1e3:.0f} kB back), "
          f"W={opts.window}, {a.threads} client threads, {a.seconds:.0f}s, {os.cpu_count()} cores\n")
    print(f"{'workers':>8s}{'bundles/s':>12s}{'requests/s':>14s}{'MB/s out':>10s}{'Redis CPU':>11s}"
          f"{'ceiling bundles/s':>19s}{'ceiling requests/s':>20s}")
    for k, bps, rps, mbs, cpu, _, _ in rows:
        ceil = bps / max(cpu, 1e-3)
        print(f"{k:8d}{bps:12.0f}{rps:14.0f}{mbs:10.1f}{cpu * 100:10.0f}%{ceil:19.0f}{ceil * n:20.0f}")
    print("\nCPU ms per bundle (round trip: request out, reply back), by process:")
    print(f"{'workers':>8s}{'client':>9s}{'workers':>9s}{'redis':>9s}{'total':>9s}")
    for k, *_, per, _ in rows:
        w = sum(v for p, v in per.items() if p.startswith("worker"))
        print(f"{k:8d}{per['client']:9.3f}{w:9.3f}{per['redis']:9.3f}{per['client'] + w + per['redis']:9.3f}")
    best = max(rows, key=lambda x: x[1])
    print(f"\nextrapolated to a full Redis core: {best[1] / max(best[4], 1e-3):,.0f} bundles/s, "
          f"{best[1] / max(best[4], 1e-3) * n:,.0f} requests/s (null op)")
    print(f"\nreal networks, one worker, Cornell box {a.size}x{a.size}, {a.spp} spp (CPU seconds of the frame):\n")
    print(f"{'network':>10s}{'requests':>11s}{'worker CPU':>12s}{'Redis CPU':>11s}{'XADDs':>8s}"
          f"{'req/s per worker':>18s}{'req/s per Redis core':>22s}{'workers one Redis feeds':>25s}")
    for name, (req, wcpu, rcpu, xadds, _) in fed.items():
        print(f"{name:>10s}{req:11d}{wcpu:12.2f}{rcpu:11.2f}{xadds:8d}{req / max(wcpu, 1e-3):18,.0f}"
              f"{req / max(rcpu, 1e-3):22,.0f}{wcpu / max(rcpu, 1e-3):25.0f}")
    print("\n(workers one Redis feeds = worker CPU / Redis CPU for the same frame: Redis's work grows with the "
          "bytes and bundles moved,\n the workers' with the requests; target >= 100)")
    return 0


def _null_op(url: str, r, k: int, a, opts, sp: Path, scene, b, cpu) -> tuple:
    """One null-op measurement with ``k`` replicas: (k, bundles/s, requests/s, MB/s out, Redis CPU
    per second (the busiest Redis), CPU ms per bundle by process, CPU per second of every Redis)."""
    from lightnet.distribution.channel import Channel
    from lightnet.distribution.placement import ClusterPlacement
    from lightnet.network import parse_manifest
    from lightnet.render import RenderSettings
    from lightnet.cluster.frames import FrameDispatcher
    n = opts.max_requests
    m = parse_manifest({"network": f"null{k}", "output": "null",
                        "nodes": {"null": {"op": "null", "placement": "cluster", "replicas": k}}})
    coord = FrameDispatcher(url, opts, local_renderer=True)
    s = coord.open(coord.store(sp, scene), m, RenderSettings(spp=1))
    try:
        s.wait_ready()
        ch = Channel(r, s.keys, m.name)
        net = ClusterPlacement(scene, m, s.keys, ch, opts, roots=["null"]).build()
        op = net.output
        op.compute(b)
        count = [0]
        stop = time.monotonic() + a.seconds

        def drive():
            while time.monotonic() < stop:
                op.compute(b)
                count[0] += 1
        procs0 = cpu()
        t0 = time.perf_counter()
        ts = [threading.Thread(target=drive) for _ in range(a.threads)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        wall = time.perf_counter() - t0
        procs1 = cpu()
        # CPU per second of each Redis ("redis" alone, or each cluster node "redis0", "redis1", ...)
        each = [p for p in procs0 if p.startswith("redis") and p != "redis"] or ["redis"]
        redis_cpu = {p: (procs1[p] - procs0[p]) / wall for p in each}
        per = {p: (procs1[p] - procs0[p]) / max(count[0], 1) * 1e3 for p in procs0}
        net.close()
        ch.close()
        return (k, count[0] / wall, count[0] * n / wall, ch.stats.bytes_out / wall / 1e6,
                max(redis_cpu.values()), per, redis_cpu)
    finally:
        s.close()


def _cpu(by_process: dict[str, float]) -> dict[str, float]:
    """CPU seconds by process, with every Redis ("redis", "redis1", ...) also summed as "redis"."""
    out = dict(by_process)
    out["redis"] = sum(v for p, v in by_process.items() if p.startswith("redis"))
    return out


def _cluster_main(a, opts, sp: Path, scene, b, n: int) -> int:
    """``--cluster``: the null-op ceiling on a Redis Cluster of each ``--masters`` count."""
    from lightnet.distribution.link import connect
    from lightnet.cluster.local import Workers
    from cluster_common import proc_cpu
    from helpers.redis_cluster import RedisClusterHarness
    results = []
    for masters in a.masters:
        d = Path(tempfile.mkdtemp(prefix=f"broker-cluster{masters}-"))
        with RedisClusterHarness(d, masters=masters, replicas=0) as rc:
            w = Workers(rc.url, d, args=["--import", "broker"])
            try:
                names = [w.start().name for _ in range(max(a.workers))]
                r = connect(rc.url)
                w.wait_alive(r, "lightop", names)

                def cpu() -> dict[str, float]:
                    got = {"client": proc_cpu(os.getpid()),
                           **{f"worker{i}": proc_cpu(p.pid) for i, p in enumerate(w.procs)},
                           **{f"redis{i}": proc_cpu(node.proc.pid) for i, node in enumerate(rc.nodes)}}
                    got["redis"] = sum(v for p, v in got.items() if p.startswith("redis"))
                    return got
                for k in a.workers:
                    results.append((masters, _null_op(rc.url, r, k, a, opts, sp, scene, b, cpu)))
            finally:
                w.stop_all()
    print(f"\nbroker on a Redis Cluster: null op, {n} requests per bundle, W={opts.window}, {a.threads} client "
          f"threads, {a.seconds:.0f}s, {os.cpu_count()} cores\n")
    print(f"{'masters':>8s}{'workers':>8s}{'bundles/s':>11s}{'Redis CPU, each master':>26s}{'Redis ms/bundle':>17s}"
          f"{'ceiling bundles/s':>19s}{'if even':>9s}{'ceiling requests/s':>20s}")
    for masters, (k, bps, rps, _, busiest, per, each) in results:
        ceil = bps / max(busiest, 1e-3)
        masters_cpu = [each[p] for p in sorted(each)]
        even = bps / max(sum(masters_cpu) / len(masters_cpu), 1e-3)
        shares = " ".join(f"{c * 100:.1f}%" for c in masters_cpu)
        print(f"{masters:8d}{k:8d}{bps:11.0f}{shares:>26s}{per['redis']:17.3f}{ceil:19.0f}{even:9.0f}{ceil * n:20.0f}")
    print("\n(ceiling = bundles/s / the busiest master's CPU per second: where that master's core is full; 'if even':"
          " the same\n with the load spread evenly over the masters, as with many callers, each with its reply stream"
          " of its own.\n On a machine with fewer cores than clients + workers + masters the clients saturate first:"
          " the ceilings are extrapolated.)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
