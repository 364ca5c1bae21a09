"""lightnet's OBJ reader against Mitsuba 3's on a 1M-triangle OBJ: seconds and peak memory.

    nice .venv/bin/python bench/obj_parse.py [--triangles 1000000] [--repeat 1]

Writes a bumpy square terrain with ``v``/``vt``/``vn`` per vertex and ``f a/b/c a/b/c a/b/c`` faces
into a temporary folder, then reads it in one fresh child process per reader, so each peak
resident size (``ru_maxrss``) is that reader's own: lightnet's ``read_obj`` and Mitsuba 3's
``mi.load_dict({'type': 'obj', ...})`` under ``scalar_rgb``. Both children report the time of the
read alone (imports excluded), the peak RSS of the process and the peak above the process after
its imports (what the read itself added). The triangle counts and surface areas are compared so
a fast wrong read cannot pass. This parent imports neither numpy nor Mitsuba: a child's
``ru_maxrss`` starts from its parent's size at fork.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def _write_obj(path: Path, n_tris: int) -> None:
    """The terrain as OBJ text (in a child: numpy here would inflate the readers' ru_maxrss)."""
    import math

    import numpy as np

    k = max(2, int(math.sqrt(n_tris / 2)))
    x, z = np.meshgrid(np.linspace(-1, 1, k + 1), np.linspace(-1, 1, k + 1))
    y = 0.05 * np.sin(40 * x) * np.cos(37 * z)
    v = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    uv = np.stack([(x + 1) / 2, (z + 1) / 2], axis=-1).reshape(-1, 2)
    n = np.stack([-2.0 * np.cos(40 * x) * np.cos(37 * z), np.ones_like(x), 1.85 * np.sin(40 * x) * np.sin(37 * z)],
                 axis=-1).reshape(-1, 3)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    i = np.arange((k + 1) * (k + 1)).reshape(k + 1, k + 1) + 1
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    with open(path, "w") as out:
        out.write(f"# bench/obj_parse.py terrain: {len(v)} vertices, {len(f)} triangles\n")
        np.savetxt(out, v, fmt="v %.6f %.6f %.6f")
        np.savetxt(out, uv, fmt="vt %.6f %.6f")
        np.savetxt(out, n, fmt="vn %.6f %.6f %.6f")
        np.savetxt(out, np.repeat(f, 3, axis=1), fmt="f %d/%d/%d %d/%d/%d %d/%d/%d")


def _child(reader: str, path: str) -> dict:
    import os
    import resource
    import time

    import numpy as np

    def cpu() -> float:
        t = os.times()
        return t.user + t.system

    if reader == "lightnet":
        from lightnet.scene.obj_loader import parse_obj, read_obj

        t0 = time.perf_counter()
        parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")  # numba's start-up and the kernels' load
        startup = time.perf_counter() - t0
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0, c0 = time.perf_counter(), cpu()
        m = read_obj(path)
        seconds, cpu_s = time.perf_counter() - t0, cpu() - c0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        tris = m.vertices[m.faces]
        area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum()
        n, arrays = len(m.faces), sum(a.nbytes for a in (m.vertices, m.faces, m.uvs, m.normals, m.uv_index,
                                                         m.normal_index, m.face_material))
    else:
        import mitsuba as mi

        t0 = time.perf_counter()
        mi.set_variant("scalar_rgb")
        startup = time.perf_counter() - t0
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0, c0 = time.perf_counter(), cpu()
        mesh = mi.load_dict({"type": "obj", "filename": path})
        seconds, cpu_s = time.perf_counter() - t0, cpu() - c0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        n, area, arrays = int(mesh.face_count()), float(mesh.surface_area()), None
    return {"reader": reader, "seconds": seconds, "cpu": cpu_s, "startup": startup, "peak_mb": peak / 1024,
            "added_mb": (peak - base) / 1024, "triangles": n, "area": float(area),
            "arrays_mb": None if arrays is None else arrays / 2**20}


def _run(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, __file__, *args], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--triangles", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=1, help="children per reader (the best time is kept)")
    ap.add_argument("--child", nargs=2, metavar=("READER", "FILE"), help=argparse.SUPPRESS)
    ap.add_argument("--make", nargs=2, metavar=("FILE", "TRIANGLES"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.make:
        _write_obj(Path(a.make[0]), int(a.make[1]))
        return
    if a.child:
        print(json.dumps(_child(*a.child)))
        return
    with tempfile.TemporaryDirectory(prefix="lightnet-objbench-") as tmp:
        path = Path(tmp) / "terrain.obj"
        subprocess.run([sys.executable, __file__, "--make", str(path), str(a.triangles)], check=True)
        size = path.stat().st_size / 2**20
        rows = {}
        # Not timed: compiles lightnet's kernels where the cache is stale (a fresh checkout, an edit).
        subprocess.run([sys.executable, "-c", "from lightnet.scene.obj_loader import parse_obj; "
                        "parse_obj(b'v 0 0 0\\nv 1 0 0\\nv 0 1 0\\nf 1 2 3\\n')"], check=True)
        for reader in ("lightnet", "mitsuba"):
            runs = [_run(["--child", reader, str(path)]) for _ in range(a.repeat)]
            rows[reader] = dict(min(runs, key=lambda r: r["seconds"]))
            rows[reader]["cpu"] = min(r["cpu"] for r in runs)
            rows[reader]["peak_mb"] = max(r["peak_mb"] for r in runs)
            rows[reader]["added_mb"] = max(r["added_mb"] for r in runs)
    ours, theirs = rows["lightnet"], rows["mitsuba"]
    print(f"OBJ: {ours['triangles']} triangles, {size:.1f} MiB of text (v/vt/vn, f a/b/c)")
    for r in (ours, theirs):
        extra = f", final arrays {r['arrays_mb']:.0f} MB" if r["arrays_mb"] is not None else ""
        print(f"  {r['reader']:9s} {r['seconds']:6.2f} s ({r['cpu']:.2f} s CPU)   peak RSS {r['peak_mb']:5.0f} MB   "
              f"added by the read {r['added_mb']:5.0f} MB{extra}   (start-up before it {r['startup']:.2f} s)")
    print(f"  lightnet / mitsuba: time {ours['seconds'] / theirs['seconds']:.2f}x, CPU {ours['cpu'] / theirs['cpu']:.2f}x, peak RSS "
          f"{ours['peak_mb'] / theirs['peak_mb']:.2f}x, added {ours['added_mb'] / max(theirs['added_mb'], 1e-9):.2f}x")
    same = ours["triangles"] == theirs["triangles"] and abs(ours["area"] - theirs["area"]) <= 1e-4 * theirs["area"]
    print(f"  same triangles and area: {same} ({ours['triangles']} / {theirs['triangles']}, "
          f"{ours['area']:.6f} / {theirs['area']:.6f})")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
