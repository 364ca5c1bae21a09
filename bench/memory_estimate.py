"""The builder's memory estimate (lightnet/network/memory.py) beside the peak RSS of a real render,
for every preset network on the Cornell box: the estimate is meant as an upper bound.

    .venv/bin/python bench/memory_estimate.py [--spp 4] [--threads 2] [--networks gi,direct]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from lightnet.limits import format_bytes
from lightnet.network import load_manifest
from lightnet.network.memory import estimate
from lightnet.network.presets import preset_path
from lightnet.scene import load_scene

SCENE = Path(__file__).resolve().parents[1] / "examples" / "cornell-box" / "scene.yaml"
PRESETS = ["direct", "pathtrace", "caustics", "photon-gi", "gi"]


def peak_rss(argv: list[str]) -> tuple[int, float]:
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(p.pid, 0)
    return os.waitstatus_to_exitcode(status), usage.ru_maxrss * 1024.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--networks", default=",".join(PRESETS))
    a = ap.parse_args()
    scene = load_scene(SCENE)
    print(f"Cornell box 256x256, {a.spp} spp, {a.threads} threads")
    print(f"{'network':12s} {'estimate':>10s} {'peak RSS':>10s} {'ratio':>6s}  largest parts")
    with tempfile.TemporaryDirectory() as d:
        for name in a.networks.split(","):
            items = estimate(load_manifest(name), scene, threads=a.threads)
            est = sum(i.bytes for i in items)
            rc, rss = peak_rss([sys.executable, "-m", "lightnet.cli", "render", str(SCENE), "--network", name,
                                "--spp", str(a.spp), "--threads", str(a.threads), "-q", "-o", f"{d}/{name}.exr"])
            parts = ", ".join(f"{i.node + '.' if i.node else ''}{i.param} {format_bytes(i.bytes)}" for i in items[:4])
            status = "" if rc == 0 else f"  (exit {rc})"
            print(f"{name:12s} {format_bytes(est):>10s} {format_bytes(rss):>10s} {est / rss:6.1f}  {parts}{status}",
                  flush=True)
    return 0


if __name__ == "__main__":
    assert preset_path("direct") is not None
    sys.exit(main())
