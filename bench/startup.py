"""Whole-process time of ``lightnet render`` of the Cornell box at 1 spp (issue 13, item 7): wall
and CPU (user + system, from the child's rusage: what to compare on a machine other jobs share),
best and median of N runs, with numba's own cache loader (LIGHTNET_NUMBA_FULL_REFRESH=1) side by
side, interleaved. Prints numbers only.

    python bench/startup.py [--runs 7] [--network direct] [--verbose]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIGHTNET = Path(sys.executable).with_name("lightnet")


def run_once(network: str, out: Path, env: dict) -> tuple[float, float]:
    cmd = [str(LIGHTNET), "render", str(REPO / "examples/cornell-box/scene.yaml"), "--network", network,
           "--spp", "1", "-q", "-o", str(out)]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"{' '.join(cmd)} failed with status {status}")
    return wall, ru.ru_utime + ru.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--network", default="direct")
    ap.add_argument("--verbose", action="store_true", help="also print one run's --verbose breakdown")
    a = ap.parse_args(argv)
    modes = {"fast kernel loads (default)": {}, "numba's own loader": {"LIGHTNET_NUMBA_FULL_REFRESH": "1"}}
    res = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "o.exr"
        run_once(a.network, out, dict(os.environ))          # warm the kernel cache and the disk cache
        for _ in range(a.runs):
            for m, extra in modes.items():
                env = dict(os.environ)
                env.pop("LIGHTNET_NUMBA_FULL_REFRESH", None)
                env.update(extra)
                res[m].append(run_once(a.network, out, env))
        print(f"lightnet render cornell-box --network {a.network} --spp 1, whole process, {a.runs} runs "
              f"(load average {os.getloadavg()[0]:.1f}):")
        for m, rows in res.items():
            w, c = [r[0] for r in rows], [r[1] for r in rows]
            print(f"  {m:28s} wall best {min(w):.3f} s median {statistics.median(w):.3f} s   "
                  f"CPU best {min(c):.3f} s median {statistics.median(c):.3f} s")
        if a.verbose:
            subprocess.run([str(LIGHTNET), "render", str(REPO / "examples/cornell-box/scene.yaml"), "--network",
                            a.network, "--spp", "1", "-q", "-v", "-o", str(out)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
