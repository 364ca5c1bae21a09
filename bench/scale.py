"""How loading, BVH build, memory, tracing and a frame grow with the triangle count.

    .venv/bin/python bench/scale.py [--size 128] [--spp 1] [--synthetic 2000000] [--only bunny,sponza]

Scenes: the Stanford bunny (PLY, 69k triangles, in a box with a light), Sponza (Mitsuba 0.6 XML +
.serialized, 66k), the Wooden Staircase (Mitsuba 0.6 XML + 774 OBJ files, 262k) from
../shared/scenes, and a synthetic bumpy terrain of ``--synthetic`` triangles written as a binary
PLY to a temporary folder. Each scene runs in its own process, so peak memory (ru_maxrss) is that
scene's alone. Columns:

* load: scene file and mesh parsing (Scene construction without the BVH);
* BVH: Embree's build (it builds on the first query);
* peak MiB: the process's peak resident memory, Python, numba and Embree included;
* Mrays/s: closest-hit queries of camera rays through the scene (``RayTracer.intersect``, one
  thread, batches of 65 536);
* frame: a ``--size`` square frame at ``--spp`` with the ``direct`` network (2 threads).

Last, the OBJ loader against trimesh on the staircase's 774 OBJ files (same triangles, checked),
and the growth exponent of each column between the smallest and largest scene
(time ~ triangles^k: 1 is linear).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))
SCENES = REPO.parent / "shared" / "scenes"


def _bunny_doc() -> dict:
    return {"camera": {"look_at": {"origin": [-0.02, 0.11, 0.35], "target": [-0.02, 0.1, 0]}, "fov": 40,
                       "width": 64, "height": 64},
            "materials": {"grey": {"type": "diffuse", "reflectance": 0.7}},
            "shapes": [{"type": "mesh", "file": "bunny.ply", "material": "grey"},
                       {"type": "rectangle", "emitter": {"type": "area", "radiance": 10},
                        "to_world": [[0.1, 0, 0, 0], [0, 0, -0.1, 0.4], [0, 0.1, 0, 0], [0, 0, 0, 1]]}]}


def _synthetic(folder: Path, n_tris: int) -> Path:
    """A bumpy square terrain of about n_tris triangles as a binary PLY, with a scene beside it."""
    k = max(2, int(math.sqrt(n_tris / 2)))
    x, z = np.meshgrid(np.linspace(-1, 1, k + 1), np.linspace(-1, 1, k + 1))
    y = 0.05 * np.sin(40 * x) * np.cos(37 * z)
    v = np.stack([x, y, z], axis=-1).reshape(-1, 3).astype("<f4")
    i = np.arange((k + 1) * (k + 1)).reshape(k + 1, k + 1)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
    rec["n"], rec["i"] = 3, f
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    (folder / "terrain.ply").write_bytes(head.encode() + v.tobytes() + rec.tobytes())
    return folder


def _terrain_doc() -> dict:
    return {"camera": {"look_at": {"origin": [0, 1.2, 2.2], "target": [0, 0, 0]}, "fov": 45, "width": 64, "height": 64},
            "materials": {"grey": {"type": "diffuse", "reflectance": 0.6, "twosided": True}},
            "shapes": [{"type": "mesh", "file": "terrain.ply", "material": "grey"},
                       {"type": "rectangle", "emitter": {"type": "area", "radiance": 5},
                        "to_world": [[0.5, 0, 0, 0], [0, 0, -0.5, 2], [0, 0.5, 0, 0], [0, 0, 0, 1]]}]}


def measure(name: str, size: int, spp: int, synthetic: int, tmp: str) -> dict:
    """One scene, in this process: the row's numbers."""
    from lightnet.network import build_network, load_manifest
    from lightnet.render import Renderer, RenderSettings
    from lightnet.scene import Scene, load_scene_file, parse_scene

    import trimesh  # noqa: F401  imported before the clock starts: load times are parsing, not imports

    warm = Scene(parse_scene({"camera": {"look_at": {"origin": [0, 0, 3], "target": [0, 0, 0]}, "fov": 40,
                                         "width": 8, "height": 8},
                              "shapes": [{"type": "rectangle", "emitter": {"type": "area", "radiance": 1}}]}, Path(tmp)))
    warm.tracer.intersect(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))  # jitted kernels loaded
    t0 = time.perf_counter()
    if name == "bunny":
        desc = parse_scene(_bunny_doc(), SCENES / "bunny")
    elif name == "synthetic":
        desc = parse_scene(_terrain_doc(), Path(tmp))
    else:
        desc = load_scene_file(SCENES / name / "scene.xml")
    desc.camera.width = size
    desc.camera.height = size
    sc = Scene(desc)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    sc.tracer.intersect(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
    t_bvh = time.perf_counter() - t0
    # Camera rays through a 256x256 grid, traced in batches.
    u, v = np.meshgrid(np.linspace(-0.4, 0.4, 256), np.linspace(-0.4, 0.4, 256))
    m = desc.camera.to_world
    d_local = np.stack([-u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    d = d_local @ m[:3, :3].T
    d /= np.linalg.norm(d, axis=1)[:, None]
    o = np.broadcast_to(m[:3, 3], d.shape).copy()
    reps, n = 0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 1.5 or reps < 2:
        h = sc.tracer.intersect(o, d)
        n += len(o)
        reps += 1
    rays = n / (time.perf_counter() - t0)
    hit_frac = float(h.hit.mean())
    net = build_network(load_manifest("direct"), sc, seed=1, threads=2)
    net.setup()
    t0 = time.perf_counter()
    Renderer(sc, net, RenderSettings(spp=spp, seed=1, threads=2)).render()
    t_frame = time.perf_counter() - t0
    net.close()
    return {"scene": name, "triangles": int(len(sc.triangles)), "load": t_load, "bvh": t_bvh,
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "mrays": rays / 1e6,
            "hit": hit_frac, "frame": t_frame}


def obj_vs_trimesh() -> str:
    import trimesh

    from lightnet.scene.obj_loader import read_obj

    files = sorted((SCENES / "staircase" / "models").glob("*.obj"))
    t0 = time.perf_counter()
    ours = [read_obj(f).triangles() for f in files]
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    theirs = []
    for f in files:
        m = trimesh.load(str(f), force="mesh", process=False)
        theirs.append(np.asarray(m.vertices)[np.asarray(m.faces)])
    t_tm = time.perf_counter() - t0
    same = all(np.array_equal(a, b) for a, b in zip(ours, theirs))
    n = sum(len(a) for a in ours)
    return (f"staircase OBJ ({len(files)} files, {n} triangles): lightnet obj_loader {t_ours:.2f} s, "
            f"trimesh {trimesh.__version__} {t_tm:.2f} s; same triangles: {same}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--synthetic", type=int, default=2_000_000)
    ap.add_argument("--only", default="bunny,sponza,staircase,synthetic")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--tmp", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--make", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.make:
        _synthetic(Path(a.tmp), a.synthetic)
        return
    if a.one:
        print(json.dumps(measure(a.one, a.size, a.spp, a.synthetic, a.tmp)))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        names = a.only.split(",")
        if "synthetic" in names:
            # In a process of its own: a child's peak memory (ru_maxrss) starts from its parent's
            # size at fork, so this process must stay small.
            subprocess.run([sys.executable, __file__, "--make", "--tmp", tmp, "--synthetic", str(a.synthetic)], check=True)
        for name in names:
            env = {**os.environ, "PYTHONPATH": str(REPO / "shared")}
            p = subprocess.run([sys.executable, __file__, "--one", name, "--size", str(a.size), "--spp", str(a.spp),
                                "--synthetic", str(a.synthetic), "--tmp", tmp], capture_output=True, text=True, env=env)
            if p.returncode != 0:
                print(f"{name}: failed\n{p.stderr[-2000:]}", file=sys.stderr)
                continue
            rows.append(json.loads(p.stdout.strip().splitlines()[-1]))
    print(f"{'scene':10s} {'triangles':>10s} {'load s':>8s} {'BVH s':>7s} {'peak MiB':>9s} {'Mrays/s':>8s} "
          f"{'hit':>5s} {f'frame s ({a.size}^2, {a.spp} spp)':>22s}")
    for r in sorted(rows, key=lambda r: r["triangles"]):
        print(f"{r['scene']:10s} {r['triangles']:10d} {r['load']:8.2f} {r['bvh']:7.2f} {r['peak_mib']:9.0f} "
              f"{r['mrays']:8.2f} {r['hit']:5.2f} {r['frame']:22.2f}")
    if len(rows) >= 2:
        lo, hi = min(rows, key=lambda r: r["triangles"]), max(rows, key=lambda r: r["triangles"])
        ratio = math.log(hi["triangles"] / lo["triangles"])
        grow = {k: math.log(hi[k] / lo[k]) / ratio for k in ("load", "bvh", "peak_mib", "mrays", "frame")
                if lo[k] > 0 and hi[k] > 0}
        print(f"growth {lo['scene']} -> {hi['scene']} (value ~ triangles^k): "
              + ", ".join(f"{k} k={v:.2f}" for k, v in grow.items()))
    if "staircase" in a.only:
        print(obj_vs_trimesh())
    print(f"(machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: times are wall clock)")


if __name__ == "__main__":
    main()
