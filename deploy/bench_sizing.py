"""Sizing figures for docs/deploy.md: what a lightop worker and Redis need.

  python deploy/bench_sizing.py worker   peak RSS of a worker-like process: scene loaded (Embree BVH),
                                          then a global photon map of N photons set up
  python deploy/bench_sizing.py redis    Redis used_memory above idle during a cluster frame, for
                                          bundle sizes (max_requests) and windows (W), and the bytes
                                          of one job's finished tiles
Each case runs in a fresh process (worker) or a fresh redis-server (redis). Prints a table.
"""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"
SCENES = REPO.parent / "shared" / "scenes"


def _rss_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def scene_file(tmp: Path, mesh: str | None) -> Path:
    doc = yaml.safe_load(CORNELL.read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = 32
    if mesh:
        shutil.copy(SCENES / mesh, tmp / Path(mesh).name)
        doc["shapes"] = [s for s in doc["shapes"] if s["type"] != "cube"] + [
            {"type": "mesh", "file": Path(mesh).name, "material": "white",
             "to_world": [[4, 0, 0, 0], [0, 4, 0, -1.13], [0, 0, 4, 0], [0, 0, 0, 1]]}]
    p = tmp / "scene.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def worker_case(mesh: str | None, photons: int) -> dict:
    """One case, in this process: RSS after imports, after the scene, after the photon map's setup."""
    import numpy  # noqa: F401 - counted in the baseline
    from lightnet.network import build_network, parse_manifest
    from lightnet.scene import load_scene
    base = _rss_mb("VmRSS")
    with tempfile.TemporaryDirectory() as tmp:
        scene = load_scene(scene_file(Path(tmp), mesh))
    after_scene = _rss_mb("VmRSS")
    m = parse_manifest({"network": "size", "output": "g", "nodes": {"g": {"op": "photonmap", "params": {
        "map": "global", "photons": photons, "k": 50, "max_radius": 0.2, "chunk_size": min(photons, 200000)}}}})
    net = build_network(m, scene)
    t = time.perf_counter()
    net.setup()
    return {"triangles": int(len(scene.triangles)), "photons": photons, "imports_mb": base,
            "scene_mb": after_scene - base, "setup_s": time.perf_counter() - t,
            "peak_mb": _rss_mb("VmHWM"), "after_setup_mb": _rss_mb("VmRSS")}


def bench_worker() -> None:
    cases = [(None, 100_000), (None, 1_000_000), (None, 4_000_000),
             ("bunny/bunny.ply", 1_000_000), ("sponza/sponza_merged.ply", 1_000_000)]
    print(f"{'scene':<28} {'triangles':>9} {'photons':>9} {'imports':>8} {'+scene':>8} {'after setup':>11} "
          f"{'peak RSS':>9} {'setup':>7}")
    for mesh, n in cases:
        if mesh and not (SCENES / mesh).is_file():
            print(f"{mesh:<28} (missing)")
            continue
        out = subprocess.run([sys.executable, __file__, "worker-case", json.dumps([mesh, n])],
                             capture_output=True, text=True, timeout=1200)
        if out.returncode:
            print(f"{mesh or 'cornell box':<28} failed: {out.stderr[-500:]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{'cornell box' + (' + ' + Path(mesh).stem if mesh else ''):<28} {r['triangles']:>9} {n:>9} "
              f"{r['imports_mb']:>6.0f}MB {r['scene_mb']:>6.0f}MB {r['after_setup_mb']:>9.0f}MB "
              f"{r['peak_mb']:>7.0f}MB {r['setup_s']:>6.1f}s", flush=True)


def bench_redis() -> None:
    import redis as redis_py

    from lightnet.distribution.options import ClusterOptions
    from lightnet.network import parse_manifest
    from lightnet.render import RenderSettings
    from lightnet.scene import load_scene
    from lightnet.cluster.frames import FrameDispatcher
    from lightnet.cluster.local import LocalCluster

    tmp = Path(tempfile.mkdtemp())
    scene_path = tmp / "scene.yaml"
    doc = copy.deepcopy(yaml.safe_load(CORNELL.read_text()))
    doc["camera"]["width"] = doc["camera"]["height"] = 128
    scene_path.write_text(yaml.safe_dump(doc))
    scene = load_scene(scene_path)
    m = parse_manifest({"network": "pt-size", "output": "pathtrace", "nodes": {"pathtrace": {
        "op": "pathtrace", "params": {"rr_depth": 5}, "placement": "cluster", "replicas": 2}}})
    st = RenderSettings(spp=8, seed=1, tile_size=32, threads=2)
    print(f"{'max_requests':>12} {'window':>6} {'Redis peak above idle':>22} {'frame':>7}   (128x128, 8 spp, "
          f"pathtrace on 2 replicas, 2 renderer threads)")
    for max_requests, window in ((2048, 1), (2048, 3), (8192, 1), (8192, 3), (32768, 3)):
        with LocalCluster(workers=2) as c:
            r = redis_py.Redis.from_url(c.url)
            idle = r.info("memory")["used_memory"]
            peak = [idle]
            stop = threading.Event()

            def sample():
                while not stop.is_set():
                    peak[0] = max(peak[0], r.info("memory")["used_memory"])
                    time.sleep(0.005)
            th = threading.Thread(target=sample, daemon=True)
            th.start()
            opts = ClusterOptions(max_requests=max_requests, preferred=max_requests, window=window)
            coord = FrameDispatcher(c.url, opts, local_renderer=True)
            res = coord.render(coord.store(scene_path, scene), m, st)
            stop.set()
            th.join()
            print(f"{max_requests:>12} {window:>6} {(peak[0] - idle) / 1e6:>19.1f} MB {res.seconds:>6.1f}s", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    # A job's finished tiles wait in Redis until the image is written: float32 RGB per pixel.
    print("finished tiles of a job: see services/tile_wire.encode_stored_tile (per pixel: 3 floats, plus 3 per AOV layer)")


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "worker"
    if what == "worker-case":
        mesh, n = json.loads(sys.argv[2])
        print(json.dumps(worker_case(mesh, n)))
    elif what == "worker":
        bench_worker()
    elif what == "redis":
        bench_redis()
    else:
        sys.exit(__doc__)
