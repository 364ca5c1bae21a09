"""Photon-map benchmark: photons traced per second (jitted bounce kernel, and the numpy reference),
radiance lookups per second (direct k-nearest estimates, and precomputed irradiance), map memory per
photon, and the render time of networks/caustics.yaml at 256x256 for 100k and 1M photons.

usage: python bench/photons.py [--spp 16] [--threads N] [--photons 100000 1000000] [--quick]
       python bench/photons.py --gi-setup [--rounds 4]   (networks/gi.yaml's setup per node)
       python bench/photons.py --photon-gi-vs-gi [--size 256] [--spp 16] [--rounds 2]   (whole time of
                                                   both presets on the caustics example, wall and CPU)
       python bench/photons.py --projection [--photons ...] [--rounds 2]   (caustic map: stored / shot
                                                   and setup time with and without projection maps)
Prints numbers only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

import numpy as np

from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.chains import follow_specular
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.photons.photonmap import PhotonMapOp
from lightnet.network import build_network, load_manifest
from lightnet.network.manifest import Manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "examples" / "caustics" / "scene.yaml"
CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def make_op(scene, **params) -> PhotonMapOp:
    return PhotonMapOp(scene, params, [], NodeContext(name="bench", seed=0))


def camera_requests(scene, n: int) -> RequestBundle:
    """Diffuse primary hits of n random camera rays (the renderer's first segment, without the
    mirrors and glass behind it): a realistic request bundle."""
    cam = scene.camera
    rng = np.random.default_rng(1)
    o, d = cam.generate_rays(rng.uniform(0, cam.width, n), rng.uniform(0, cam.height, n))
    return follow_specular(scene, np.uint64(0), o, d, np.arange(n, dtype=np.uint64), 0, max_segments=1).bundle()


def bench_tracing(scene, photons: int, threads: int) -> None:
    from lightnet.lighting.photons.tracing import trace_photons
    import tests_on_path  # noqa: F401  (tests/ on sys.path: the test helpers)
    from helpers.oracles import trace_photons_numpy  # the numpy reference lives with the tests
    print(f"photon tracing ({photons} photons shot, chunk 65536):")
    make_op(scene, map="global", photons=20_000, setup_threads=1).setup()  # warm caches and imports
    for kind in ("caustic", "global"):
        for t in sorted({1, threads}):
            op = make_op(scene, map=kind, photons=photons, setup_threads=t)
            rays0 = scene.tracer.rays_traced
            t0 = time.perf_counter()
            op.setup()
            op.map.tree  # built on first use otherwise
            s = time.perf_counter() - t0
            rays = scene.tracer.rays_traced - rays0
            print(f"  {kind:8s} {t:2d} thread(s): {photons / s / 1e6:6.3f} M photons/s  "
                  f"{rays / s / 1e6:6.3f} M photon rays/s  {len(op.map)} stored  ({s:.2f} s, incl. kd-tree)")
        # Tracing alone, one thread: the jitted bounce step against the numpy version it replaced.
        op = make_op(scene, map=kind, photons=photons)
        c = op.params["chunk_size"]
        for name, fn in (("kernel", trace_photons), ("numpy reference", trace_photons_numpy)):
            t0 = time.perf_counter()
            for i in range(op.setup_tasks()):
                fn(scene, op.key, i * c, min(c, photons - i * c), photons, kind)
            s = time.perf_counter() - t0
            print(f"  {kind:8s}  1 thread(s): {photons / s / 1e6:6.3f} M photons/s  tracing only, {name} ({s:.2f} s)")


def bench_lookups(scene, photons: int, n_requests: int) -> None:
    print(f"radiance lookups (1 thread, {n_requests} camera-hit requests):")
    for kind, k, radius, stride in (("caustic", 100, 0.05, 0), ("global", 200, 0.2, 0), ("global", 30, 0.2, 0),
                                    ("global", 30, 0.2, 8)):
        op = make_op(scene, map=kind, photons=photons, k=k, max_radius=radius, precompute=stride > 0,
                     precompute_stride=max(stride, 2), setup_threads=1)
        before = rss_bytes()
        t0 = time.perf_counter()
        op.setup()
        t_setup = time.perf_counter() - t0
        op.map.tree
        grown = rss_bytes() - before
        m = len(op.map)
        b = camera_requests(scene, n_requests)
        t0 = time.perf_counter()
        op.compute(b)
        s = time.perf_counter() - t0
        name = f"{kind} k={k:3d} r<={radius}" + (f" precomputed 1/{stride}" if stride else "")
        pre = op.precomputed
        extra = (f"; {len(pre)} sites, +{pre.nbytes() / m:.1f} B/photon, setup {t_setup:.2f} s on 1 thread"
                 if pre is not None else "")
        print(f"  {name:36s}: {len(b) / s / 1e3:8.1f} k lookups/s  | map: {m} photons, "
              f"{op.map.nbytes() / m:.1f} B/photon (arrays + kd-tree), RSS growth {grown / m:.1f} B/photon{extra}")


def bench_render(photon_counts: list[int], spp: int, threads: int) -> None:
    scene = load_scene(SCENE)
    base = load_manifest("caustics")
    print(f"render of caustics.yaml, {scene.camera.width}x{scene.camera.height}, {spp} spp, {threads} threads:")
    for n in photon_counts:
        nodes = copy.deepcopy(base.nodes)
        nodes["caustic"].params["photons"] = n
        man = Manifest(base.name, base.output, nodes, base.seed)
        net = build_network(man, scene, seed=0)
        t0 = time.perf_counter()
        net.setup()
        t_setup = time.perf_counter() - t0
        res = Renderer(scene, net, RenderSettings(spp=spp, threads=threads)).render()
        net.close()
        print(f"  {n:>9d} photons: setup {t_setup:6.2f} s  render {res.seconds:6.2f} s  "
              f"total {t_setup + res.seconds:6.2f} s")


def bench_gi_setup(rounds: int) -> None:
    """Setup seconds per node of networks/gi.yaml on the Cornell box (best total of ``rounds``), and
    how many global-map lookups the irradiance cache's gather made, with their summed time."""
    scene = load_scene(CORNELL)
    warm = build_network(load_manifest("gi"), scene)
    for op in warm.nodes.values():
        if "photons" in getattr(op, "params", {}):
            op.params["photons"] = 2000
    warm.setup()
    best = None
    for _ in range(rounds):
        net = build_network(load_manifest("gi"), scene)
        g = net.nodes["global"]
        seen = [0, 0.0]
        inner = g.compute

        def counted(b, inner=inner, seen=seen):
            t0 = time.perf_counter()
            out = inner(b)
            seen[0] += len(b)
            seen[1] += time.perf_counter() - t0
            return out

        g.compute = counted
        t0 = time.perf_counter()
        net.setup()
        total = time.perf_counter() - t0
        if best is None or total < best[0]:
            best = (total, dict(net.setup_seconds), tuple(seen))
    total, per_node, (n, s) = best
    nodes = "  ".join(f"{k} {v:.3f}" for k, v in per_node.items() if v >= 0.0005)
    print(f"gi.yaml setup on the Cornell box, best of {rounds}: {total:.3f} s  ({nodes})")
    print(f"  global-map lookups from the gather: {n}, {s:.3f} s summed over threads")


def bench_projection(photon_counts: list[int], rounds: int, threads: int) -> None:
    """The caustic map of the caustics example, shot as the lights emit and aimed at the specular
    objects (projection maps): photons stored per photon shot, setup seconds (best of ``rounds``,
    interleaved), stored photons per setup second."""
    scene = load_scene(SCENE)
    make_op(scene, map="caustic", photons=20_000).setup()    # JIT warm-up
    print(f"caustic map on {SCENE.relative_to(REPO)}, {threads} setup threads, best of {rounds}:")
    for n in photon_counts:
        best = {}
        for _ in range(rounds):
            for proj in (False, True):
                op = make_op(scene, map="caustic", photons=n, projection=proj, setup_threads=threads)
                t0 = time.perf_counter()
                op.setup()
                t = time.perf_counter() - t0
                if proj not in best or t < best[proj][0]:
                    best[proj] = (t, op.stats["photons_stored"])
        for proj in (False, True):
            t, stored = best[proj]
            print(f"  {n:>9d} shot, projection {'on ' if proj else 'off'}: {stored:>9d} stored "
                  f"({100 * stored / n:5.1f} % of shot)  setup {t:6.2f} s  {stored / t / 1e3:8.1f} k stored/s")


def bench_photon_gi_vs_gi(size: int, spp: int, rounds: int, threads: int) -> None:
    """photon-gi.yaml against gi.yaml at equal spp on the caustics example: setup + render, wall
    and process CPU seconds (CPU time is what to compare on a machine other jobs share), best of
    ``rounds``, the two interleaved."""
    import tempfile

    import yaml

    doc = yaml.safe_load(SCENE.read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = size
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scene.yaml"
        path.write_text(yaml.safe_dump(doc))
        scene = load_scene(path)
    best: dict[str, tuple] = {}
    for _ in range(rounds):
        for name in ("gi", "photon-gi"):
            net = build_network(load_manifest(name), scene, seed=0)
            c0, t0 = time.process_time(), time.perf_counter()
            net.setup()
            cs, ts = time.process_time() - c0, time.perf_counter() - t0
            c0 = time.process_time()
            res = Renderer(scene, net, RenderSettings(spp=spp, threads=threads)).render()
            cr = time.process_time() - c0
            net.close()
            row = (ts + res.seconds, cs + cr, ts, res.seconds, cs, cr)
            if name not in best or row[1] < best[name][1]:
                best[name] = row
    print(f"caustics example {size}x{size}, {spp} spp, {threads} threads, best CPU of {rounds}:")
    for name, (w, c, ts, tr, cs, cr) in best.items():
        print(f"  {name:10s} wall {w:6.2f} s (setup {ts:.2f} + render {tr:.2f})  CPU {c:6.2f} s "
              f"(setup {cs:.2f} + render {cr:.2f})")
    g, p = best["gi"], best["photon-gi"]
    print(f"  photon-gi / gi: wall {p[0] / g[0]:.2f}x  CPU {p[1] / g[1]:.2f}x")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--photons", type=int, nargs="+", default=[100_000, 1_000_000])
    p.add_argument("--quick", action="store_true", help="small counts, for a smoke run")
    p.add_argument("--gi-setup", action="store_true", help="only gi.yaml's setup time per node")
    p.add_argument("--rounds", type=int, default=4, help="with --gi-setup or --projection: best of N")
    p.add_argument("--projection", action="store_true", help="only the caustic map with and without projection")
    p.add_argument("--photon-gi-vs-gi", action="store_true", help="only photon-gi.yaml against gi.yaml")
    p.add_argument("--size", type=int, default=256, help="with --photon-gi-vs-gi: image size")
    a = p.parse_args(argv)
    if a.photon_gi_vs_gi:
        bench_photon_gi_vs_gi(a.size, a.spp, a.rounds, a.threads)
        return 0
    if a.projection:
        bench_projection(a.photons, a.rounds, a.threads)
        return 0
    if a.gi_setup:
        bench_gi_setup(a.rounds)
        return 0
    scene = load_scene(SCENE)
    n_trace = 100_000 if a.quick else 1_000_000
    print(f"machine: {os.cpu_count()} cores; numpy {np.__version__}; python {sys.version.split()[0]}")
    bench_tracing(scene, n_trace, a.threads)
    bench_lookups(scene, n_trace, 20_000 if a.quick else 100_000)
    bench_render([min(n, 100_000) for n in a.photons] if a.quick else a.photons, 4 if a.quick else a.spp, a.threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())
