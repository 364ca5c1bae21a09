"""Cornell box throughput: camera samples/s and rays/s for `direct` and `pathtrace`, and Mitsuba 3's
samples/s on the same scene in the same run (when installed), with the ratio.

usage: python bench/cornell.py [--spp 16] [--threads N] [--repeat 2]
Also prints each image's RMSE against ../shared/reference (so speed is never bought with bias).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from lightnet.io import read_exr  # noqa: E402
from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402

REF = REPO.parent / "shared" / "reference" / "cornell-box"


def rmse(img, name):
    p = REF / f"{name}.exr"
    if not p.exists():
        return float("nan")
    return float(np.sqrt(np.mean((img - read_exr(p)[0]) ** 2)))


def run_lightnet(scene, network, spp, threads, repeat):
    """Best-of-N render and its CPU seconds (all threads), warm (JIT compiled by a small first frame)."""
    net = build_network(load_manifest(network), scene)
    Renderer(scene, net, RenderSettings(spp=1, threads=threads)).render(tiles=[Renderer(scene, net, RenderSettings()).tiles()[0]])
    best, cpu = None, None
    for _ in range(repeat):
        net = build_network(load_manifest(network), scene)
        net.setup()
        c0 = time.process_time()
        r = Renderer(scene, net, RenderSettings(spp=spp, threads=threads)).render()
        c = time.process_time() - c0
        if best is None or r.seconds < best.seconds:
            best, cpu = r, c
    return best, cpu


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--repeat", type=int, default=2, help="best of N runs (the machine is noisy)")
    a = ap.parse_args()
    scene = load_scene(REPO / "examples" / "cornell-box" / "scene.yaml")
    print(f"Cornell box 256x256, {a.spp} spp, {a.threads} threads, best of {a.repeat}")
    rows = {}
    for network, ref in (("direct", "direct"), ("pathtrace", "full")):
        r, cpu = run_lightnet(scene, network, a.spp, a.threads, a.repeat)
        rows[network] = (r.samples / r.seconds, r.samples / cpu)
        print(f"  lightnet {network:9s}: {r.seconds:6.2f}s  {r.samples / r.seconds / 1e3:8.1f}k samples/s  "
              f"({r.samples / cpu / 1e3:7.1f}k per CPU-second)  {r.rays / r.seconds / 1e6:6.2f}M rays/s  "
              f"rmse vs {ref}.exr {rmse(r.image, ref):.4f}")
    try:
        import mitsuba_ref
        variants = mitsuba_ref.available_variants()
    except Exception as exc:  # noqa: BLE001 - any failure to load Mitsuba just skips its rows
        print(f"  mitsuba: not available ({exc})")
        variants = []
    if not variants:
        print("  mitsuba: not installed; skipped (pip install mitsuba)")
    for v in variants:
        for network, depth, ref in (("direct", 2, "direct"), ("pathtrace", -1, "full")):
            best = None
            for _ in range(a.repeat):
                img, t, c = mitsuba_ref.render_timed(v, a.spp, max_depth=depth, warmup=best is None)
                best = (img, t, c) if best is None or t < best[1] else best
            n = 256 * 256 * a.spp
            sps, spc = n / best[1], n / best[2]
            print(f"  mitsuba {v:11s} {network:9s}: {best[1]:6.2f}s  {sps / 1e3:8.1f}k samples/s  "
                  f"({spc / 1e3:7.1f}k per CPU-second)  rmse vs {ref}.exr {rmse(best[0], ref):.4f}   "
                  f"lightnet/mitsuba = {rows[network][0] / sps:.2f}x wall, {rows[network][1] / spc:.2f}x CPU")


if __name__ == "__main__":
    t = time.perf_counter()
    main()
    print(f"bench wall time {time.perf_counter() - t:.1f}s")
