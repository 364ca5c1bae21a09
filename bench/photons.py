"""Photon-map benchmark: photons traced per second, radiance lookups per second, map memory per
photon, and the render time of networks/caustics.yaml at 256x256 for 100k and 1M photons.

usage: python bench/photons.py [--spp 16] [--threads N] [--photons 100000 1000000] [--quick]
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
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.photonmap import PhotonMapOp
from lightnet.network import build_network, load_manifest
from lightnet.network.manifest import Manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene
from lightnet.scene.materials import DIFFUSE

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "examples" / "caustics" / "scene.yaml"


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def make_op(scene, **params) -> PhotonMapOp:
    full = {k: p.default for k, p in PhotonMapOp.PARAMS.items()}
    full.update(params)
    return PhotonMapOp(scene, full, [], NodeContext(name="bench", seed=0))


def camera_requests(scene, n: int) -> RequestBundle:
    """Diffuse primary hits of n random camera rays: a realistic request bundle."""
    cam = scene.camera
    rng = np.random.default_rng(1)
    o, d = cam.generate_rays(rng.uniform(0, cam.width, n), rng.uniform(0, cam.height, n))
    h = scene.tracer.intersect(o, d)
    hm = np.maximum(h.material, 0)
    ok = h.hit & (scene.materials.kind[hm] == DIFFUSE)
    i = np.nonzero(ok)[0]
    wo = -d[i]
    nrm = np.where((np.einsum("ij,ij->i", h.ng[i], wo) > 0)[:, None], h.ng[i], -h.ng[i])
    return RequestBundle(h.position[i], nrm, wo, h.material[i], i.astype(np.uint64))


def bench_tracing(scene, photons: int, threads: int) -> None:
    print(f"photon tracing ({photons} photons shot, chunk 65536):")
    make_op(scene, map="global", photons=20_000, setup_threads=1).setup()  # warm caches and imports
    for kind in ("caustic", "global"):
        for t in sorted({1, threads}):
            op = make_op(scene, map=kind, photons=photons, setup_threads=t)
            rays0 = scene.tracer.rays_traced
            t0 = time.perf_counter()
            op.setup()
            s = time.perf_counter() - t0
            rays = scene.tracer.rays_traced - rays0
            print(f"  {kind:8s} {t:2d} thread(s): {photons / s / 1e6:6.3f} M photons/s  "
                  f"{rays / s / 1e6:6.3f} M photon rays/s  {len(op.map)} stored  ({s:.2f} s, incl. kd-tree)")


def bench_lookups(scene, photons: int, n_requests: int) -> None:
    print(f"radiance lookups (1 thread, {n_requests} camera-hit requests):")
    for kind, k, radius in (("caustic", 100, 0.05), ("global", 200, 0.2)):
        op = make_op(scene, map=kind, photons=photons, k=k, max_radius=radius)
        before = rss_bytes()
        op.setup()
        grown = rss_bytes() - before
        m = len(op.map)
        b = camera_requests(scene, n_requests)
        t0 = time.perf_counter()
        op.compute(b)
        s = time.perf_counter() - t0
        print(f"  {kind:8s} k={k:3d} r<={radius}: {len(b) / s / 1e3:8.1f} k lookups/s  | map: {m} photons, "
              f"{op.map.nbytes() / m:.1f} B/photon (arrays + kd-tree), RSS growth {grown / m:.1f} B/photon")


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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--photons", type=int, nargs="+", default=[100_000, 1_000_000])
    p.add_argument("--quick", action="store_true", help="small counts, for a smoke run")
    a = p.parse_args(argv)
    scene = load_scene(SCENE)
    n_trace = 100_000 if a.quick else 1_000_000
    print(f"machine: {os.cpu_count()} cores; numpy {np.__version__}; python {sys.version.split()[0]}")
    bench_tracing(scene, n_trace, a.threads)
    bench_lookups(scene, n_trace, 20_000 if a.quick else 100_000)
    bench_render([min(n, 100_000) for n in a.photons] if a.quick else a.photons, 4 if a.quick else a.spp, a.threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())
