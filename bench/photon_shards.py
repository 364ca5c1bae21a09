"""Sharded photon maps (issue 20, items 4-5): memory per worker, setup and lookup time, bytes per
lookup, for a Cornell-box global map on 1, 2 and 4 shards; optionally a cluster frame.

usage: python bench/photon_shards.py [--photons 2000000] [--shards 1 2 4] [--lookups 20000] [--k 50] [--at-once]
       python bench/photon_shards.py --cluster [--cluster-photons 200000] [--size 48] [--shards 1 2 4]

Memory: the photons are shot once here (2 threads) and their setup chunks saved; then for each
shard count one fresh process per shard plays a worker's ``finish_setup`` on them: it is handed
the chunks as the setup fan-out does (1 shard: every chunk at once, then the whole map and its
kd-tree; k shards: ``Sharding.build`` over a sequence that reads each chunk from disk when asked,
as the fan-out's ``SetupResults`` decodes each from Redis, so the split's positions and then the
shard's own photons are read one chunk at a time), and reports its peak RSS above its RSS just
before (VmHWM reset through /proc/self/clear_refs). ``--at-once``: also k shards handed every chunk
at once (what the fan-out did before it streamed). "photon memory" = the bytes a worker keeps for
lookups afterwards. ``--lookups 0`` skips the lookups (the big runs).
Lookups: camera hits of the box; the unsharded map against the in-process sharded one (bits
compared), with the hops a query makes to shards other than its caller's and the bytes those
carry (the search state each way), averaged over which shard is the caller.
Prints numbers only; nothing is asserted but bit equality of the estimates.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"
GLOBAL = dict(map="global", k=50, max_radius={"scene": 0.01}, chunk_size=65536)


def vm(field: str) -> int:
    """A /proc/self/status field in bytes (VmRSS, VmHWM)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise KeyError(field)


def reset_peak() -> bool:
    """Reset VmHWM to the current RSS (Linux >= 4.0); False where not allowed."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def shoot(photons: int, k: int, out: Path) -> tuple[float, int]:
    """Trace the global map's chunks on 2 threads, save each as out/chunk-i.npz; (seconds, stored)."""
    from lightnet.lighting.facade import NodeContext
    from lightnet.lighting.photons.photonmap import PhotonMapOp
    from lightnet.scene import load_scene
    op = PhotonMapOp(load_scene(CORNELL), {**GLOBAL, "k": k, "photons": photons}, [], NodeContext(name="global"))
    t = time.perf_counter()
    stored = 0

    def one(i: int) -> int:
        r = op.run_setup_task(i)
        np.savez(out / f"chunk-{i:05d}.npz", **{f: np.asarray(r[f], dtype=np.float32) for f in
                                                 ("position", "direction", "power")})
        return len(r["position"])
    with ThreadPoolExecutor(2) as pool:
        stored = sum(pool.map(one, range(op.setup_tasks())))
    return time.perf_counter() - t, stored


def chunks_of(folder: Path):
    for f in sorted(folder.glob("chunk-*.npz")):
        with np.load(f) as z:
            yield {k: z[k] for k in ("position", "direction", "power")}


class DiskChunks:
    """The saved chunks as a sequence, each loaded when read (nothing kept): the fan-out's
    ``SetupResults`` with the disk for Redis."""

    def __init__(self, folder: Path):
        self.files = sorted(folder.glob("chunk-*.npz"))

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> dict:
        if not 0 <= i < len(self.files):
            raise IndexError(i)
        with np.load(self.files[i]) as z:
            return {k: z[k] for k in ("position", "direction", "power")}


def worker(folder: Path, shards: int, shard: int, at_once: bool) -> dict:
    """One worker's finish_setup on the saved chunks (run in a fresh process)."""
    from lightnet.lighting.photons.kdtree_estimate import PhotonMap
    from lightnet.lighting.photons.shards import Sharding, ShardedPhotonMap
    # Compile every kernel first, on a toy map, so the measured growth is the map's.
    toy = np.random.default_rng(0).uniform(size=(5000, 3)).astype(np.float32)
    PhotonMap(toy, toy, toy).tree
    ShardedPhotonMap.in_process(toy, toy, toy, 2)
    del toy
    base = vm("VmRSS")
    exact = reset_peak()
    t = time.perf_counter()
    if shards == 1:
        parts = list(chunks_of(folder))   # what the fan-out hands finish_setup
        cat = {f: np.concatenate([p[f] for p in parts]) for f in ("position", "direction", "power")}
        m = PhotonMap(cat["position"], cat["direction"], cat["power"])
        m.tree
        del parts, cat
        held, n = m.nbytes(), len(m)
    else:
        parts = list(chunks_of(folder)) if at_once else DiskChunks(folder)
        sm = Sharding(shards, shard, peer=lambda plan, j: None).build(parts)
        own = sm.sharded.shards[shard]
        del parts
        held, n = own.nbytes(), len(own)
    seconds = time.perf_counter() - t
    return {"peak_growth": vm("VmHWM") - base, "held": held, "photons": n, "seconds": seconds,
            "exact_peak": exact, "after": vm("VmRSS") - base}


def run_worker(folder: Path, shards: int, shard: int, at_once: bool = False) -> dict:
    out = subprocess.run([sys.executable, __file__, "--worker", str(folder), "--shards", str(shards),
                          "--shard", str(shard)] + (["--at-once"] if at_once else []),
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def camera_hits(n: int):
    """Requests at the diffuse surfaces ``n`` random camera rays hit first, normals facing the camera."""
    from lightnet.lighting.bundle import RequestBundle
    from lightnet.scene import load_scene
    sc = load_scene(CORNELL)
    rng = np.random.default_rng(1)
    o, d = sc.camera.generate_rays(rng.uniform(0, sc.camera.width, n), rng.uniform(0, sc.camera.height, n))
    h = sc.tracer.intersect(o, d)
    i = np.nonzero(h.hit & (sc.materials.kind[np.maximum(h.material, 0)] == 0))[0]
    nrm = np.where((np.einsum("ij,ij->i", h.ng[i], d[i]) < 0)[:, None], h.ng[i], -h.ng[i])
    b = RequestBundle(h.position[i], nrm, -d[i], h.material[i], np.arange(len(i), dtype=np.uint64))
    return RequestBundle.for_op(b, ("position", "normal", "material")), sc


class Counting:
    """Wraps an in-process shard: rows asked per (caller-independent) visit, and state bytes."""

    def __init__(self, shard, log: list):
        self.shard, self.log = shard, log

    def begin(self, p, k, r2, heap, walk, rows):
        from lightnet.lighting.photons.shards import state_arrays
        # what RemoteShard sends and ShardHost replies (shard_router.py)
        part = heap.take(rows)
        request = sum(a.nbytes for a in state_arrays(p[rows], part if part.count.any() else None,
                                                     walk.take(rows)).values())
        self.shard.continue_search(p, k, r2, heap, walk, rows)
        reply = sum(a.nbytes for a in state_arrays(None, heap.take(rows), walk.take(rows)).values())
        self.log.append((self.shard.shard, len(rows), request + reply))
        return lambda: None


def best_of(n: int, fn):
    """(least seconds of n calls, the last result)."""
    best = float("inf")
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def lookups(folder: Path, shard_counts: list[int], n: int, k: int) -> None:
    from lightnet.lighting.photons.kdtree_estimate import PhotonMap
    from lightnet.lighting.photons.photonmap import PhotonMapOp
    from lightnet.lighting.facade import NodeContext
    from lightnet.lighting.photons.shards import ShardedPhotonMap
    parts = list(chunks_of(folder))
    cat = {f: np.concatenate([p[f] for p in parts]) for f in ("position", "direction", "power")}
    del parts
    req, sc = camera_hits(n)
    radius = PhotonMapOp(sc, {**GLOBAL, "k": k}, [], NodeContext(name="global")).max_radius
    whole = PhotonMap(cat["position"], cat["direction"], cat["power"])
    whole.flux_density(req.position[:100], req.normal[:100], k, radius)   # the tree, built
    t1, ref = best_of(3, lambda m=whole: m.flux_density(req.position, req.normal, k, radius))
    print(f"lookups: {len(req)} camera hits, k = {k}, r <= {radius:.4f}; unsharded {len(req) / t1 / 1e3:.1f} k/s "
          "(best of 3, 1 thread)")
    del whole
    for s in shard_counts:
        if s == 1:
            continue
        sm = ShardedPhotonMap.in_process(cat["position"], cat["direction"], cat["power"], s)
        dt, got = best_of(3, lambda m=sm: m.flux_density(req.position, req.normal, k, radius))
        same = got.tobytes() == ref.tobytes()
        log: list = []
        sm.sharded.shards = [Counting(x, log) for x in sm.sharded.shards]
        sm.flux_density(req.position, req.normal, k, radius)
        rows = np.zeros(s)
        byts = np.zeros(s)
        for shard, m, b in log:
            rows[shard] += m
            byts[shard] += b
        # a query's caller is any shard (the renderer's mux spreads bundles evenly): visits to the
        # caller's own shard stay in process, the others cross Redis
        remote_rows = float(np.mean([rows.sum() - rows[c] for c in range(s)])) / len(req)
        remote_bytes = float(np.mean([byts.sum() - byts[c] for c in range(s)])) / len(req)
        print(f"  {s} shards ({sm.sharded.plan.levels} top levels): {len(req) / dt / 1e3:.1f} k/s in process, "
              f"bit-identical {same}; shard visits/query {rows.sum() / len(req):.3f}, remote hops/query "
              f"{remote_rows:.3f}, bytes/lookup over Redis {remote_bytes:,.0f} (request + reply)")
        del sm


def cluster_frames(shard_counts: list[int], photons: int, size: int, spp: int, k: int,
                   strategy: str = "least-depth") -> None:
    """One frame of direct + a sharded global map on a LocalCluster with as many workers as shards."""
    sys.path.insert(0, str(REPO / "bench"))
    from cluster_common import scene_copy
    from lightnet.cluster.frames import FrameDispatcher
    from lightnet.cluster.local import LocalCluster
    from lightnet.distribution.options import ClusterOptions
    from lightnet.network import parse_manifest
    from lightnet.render import RenderSettings
    sp = scene_copy(size)
    st = RenderSettings(spp=spp, seed=1, tile_size=16, threads=2)
    ref = None
    for s in shard_counts:
        gm = {"op": "photonmap", "placement": "cluster", "shards": s,
              "params": {**GLOBAL, "exclude_direct": True, "k": k, "photons": photons}}
        doc = {"network": f"shards{s}", "output": "sum", "nodes": {"direct": {"op": "direct"}, "gm": gm,
                                                                      "sum": {"op": "combine",
                                                                              "inputs": ["direct", "gm"]}}}
        with LocalCluster(workers=s, extra_args=["--log-level", "INFO"]) as c:
            fd = FrameDispatcher(c.url, ClusterOptions(strategy=strategy), local_renderer=True)
            res = fd.render(sp, parse_manifest(doc, source=doc["network"]), st)
            crossed = crossings(c.dir, fd.last_session, s) if s > 1 else ""
        ref = res.image if ref is None else ref
        ph = res.phases
        print(f"  cluster, {s} shard(s) on {s} worker(s): lighting setup {ph.get('lighting setup', 0):.2f} s, "
              f"render frame {ph.get('render frame', 0):.2f} s; image identical to 1 shard: "
              f"{res.image.tobytes() == ref.tobytes()}{crossed}")


def crossings(logdir: Path, session: str, workers: int) -> str:
    """The frame's shard visits that crossed Redis per lookup, from the lines each worker logs as it
    leaves the session (the node's lookups; each shard's searches asked over its stream in frames)."""
    import re
    node_pat = r"slot ln:\{" + re.escape(session) + r"\}:slot:gm:(\d+): gm: \d+ bundles, (\d+) requests"
    shard_pat = r"session " + re.escape(session) + r": shard \d+ of gm: \d+ searches over its stream, (\d+) of"
    for _ in range(150):
        text = "".join(p.read_text(errors="replace") for p in logdir.glob("*.log"))
        node, shard = dict(re.findall(node_pat, text)), re.findall(shard_pat, text)
        if len(node) == workers and len(shard) >= workers:
            lookups, remote = sum(int(v) for v in node.values()), sum(int(v) for v in shard)
            return f"; {remote / max(lookups, 1):.3f} of {lookups:,} lookups' shard visits crossed Redis"
        time.sleep(0.1)
    return "; (crossings: the workers' log lines did not come)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--photons", type=int, default=2_000_000, help="photons shot (the map stores ~1.9 per shot)")
    ap.add_argument("--shards", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--lookups", type=int, default=20_000)
    ap.add_argument("--k", type=int, default=50)
    ap.add_argument("--cluster", action="store_true", help="also one frame on a LocalCluster per shard count")
    ap.add_argument("--cluster-photons", type=int, default=200_000)
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--spp", type=int, default=1)
    ap.add_argument("--strategy", default="least-depth",
                    help="the mux's strategy on --cluster (shared: one stream, no routing by position)")
    ap.add_argument("--no-routing", action="store_true",
                    help="on --cluster, the renderer's mux ignores the shards' plan (as before routing by position)")
    ap.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--shard", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--at-once", action="store_true",
                    help="also k shards handed every chunk at once (before the fan-out streamed)")
    a = ap.parse_args()
    if a.worker:
        print(json.dumps(worker(a.worker, a.shards[0], a.shard, a.at_once)))
        return
    print(f"machine: {os.cpu_count()} cores; numpy {np.__version__}; python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory(prefix="photon-shards-") as tmp:
        folder = Path(tmp)
        secs, stored = shoot(a.photons, a.k, folder)
        print(f"shooting {a.photons:,} photons (2 threads, one process): {secs:.2f} s, {stored:,} stored "
              "(on a cluster the chunks fan out over every worker hosting the node)")
        base = None
        for s in a.shards:
            rows = [run_worker(folder, s, j) for j in range(s)]
            if s == 1:
                base = rows[0]
            for j, r in enumerate(rows):
                line = (f"  {s} shard(s), shard {j}: {r['photons']:,} photons, keeps {r['held'] / 2**20:,.1f} MiB, "
                        f"peak RSS growth {r['peak_growth'] / 2**20:,.1f} MiB, build {r['seconds']:.2f} s")
                if base is not None and s > 1:
                    line += (f"; peak {r['peak_growth'] / base['peak_growth']:.3f} of the unsharded peak, "
                             f"keeps {r['held'] / base['held']:.3f} of its photon memory")
                print(line + ("" if r["exact_peak"] else " (peak not reset: includes startup)"))
            if s > 1 and base is not None:
                worst = max(r["peak_growth"] for r in rows)
                print(f"  {s} shard(s): worst peak {worst / base['held']:.3f} of the unsharded map's photon "
                      f"memory (target 1/{s} + 0.15 = {1 / s + 0.15:.3f})")
            if s > 1 and a.at_once:
                r = run_worker(folder, s, 0, at_once=True)
                print(f"  {s} shard(s), shard 0 handed every chunk at once: peak RSS growth "
                      f"{r['peak_growth'] / 2**20:,.1f} MiB"
                      + (f" ({r['peak_growth'] / base['held']:.3f} of the photon memory)" if base else ""))
        if base is not None:
            per = base["held"] / base["photons"]
            print(f"projection to 20M stored photons (linear in photons, a projection, not a run): unsharded "
                  f"keeps {20e6 * per / 2**30:.2f} GiB ({per:.0f} B/photon), peak "
                  f"{20e6 * base['peak_growth'] / base['photons'] / 2**30:.2f} GiB")
        if a.lookups:
            lookups(folder, a.shards, a.lookups, a.k)
    if a.cluster:
        if a.no_routing:   # the renderer runs in this process (local_renderer): its ShardMux finds no plan
            import lightnet.distribution.placement as placement
            placement.read_plan = lambda *args, **kw: None
        cluster_frames(a.shards, a.cluster_photons, a.size, a.spp, a.k, a.strategy)


if __name__ == "__main__":
    main()
