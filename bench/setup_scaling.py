"""Lighting setup on 1 and 2 LightOp workers (issue 19, item 3): the `lighting setup` phase (sync
point 1, RenderResult.phases) of a photon-heavy and a cache-heavy network, its workers' CPU, and a
projection to 8 and 64 workers from the measured parts.

    .venv/bin/python bench/setup_scaling.py [--size 128] [--workers 1,2] [--networks photon-gi gi]
                                            [--repeat 2]

Cluster-placed nodes (replicas = workers each): photon-gi: direct, caustic, global; gi: direct,
caustics, global, indirect (the irradiance cache's pre-pass runs on its replicas, asking gather's
remote inputs). No frame is rendered: each configuration opens a session, waits for sync point 1
and closes it. Per replica the setup report says what it did: tasks ran, rounds, and whether it
built or adopted the finished photon map.

Projection (not measured): wall times on a shared 2-core machine say little past one worker, so
the heavy node's setup is also timed in parts in this process on one thread: the photon map's
shooting (round 1, shared by the replicas), map (its finish: the map, the sites cut, the kd-tree
of the rest, of which "tree" is the tree's build; every replica), slices (round 2: the sites'
precomputed irradiance, shared) and sites (its finish: the sites' tree and the diagnostics; every
replica); "tree fetch" is what sharing the tree instead would cost (encode + decode + adopt of its
tables) and "state fetch" what the last commit's build-once fetched (the map, the values and the
trees' tables; Redis transfer not counted in either); the cache's per-round work (pre-pass, site
picks, octrees: every replica) and records (shared). setup(n) = serial + parallel / n.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "shared"))

from lightnet.cluster.frames import FrameDispatcher  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402
from lightnet.distribution.options import ClusterOptions  # noqa: E402
from lightnet.network import load_manifest, parse_manifest  # noqa: E402
from lightnet.render import RenderSettings  # noqa: E402
from cluster_common import cpu_seconds, scene_copy  # noqa: E402

PLACED = {"photon-gi": ["direct", "caustic", "global"], "gi": ["direct", "caustics", "global", "indirect"]}


def placed(name: str, replicas: int):
    doc = copy.deepcopy(load_manifest(name).raw)
    doc["network"] = f"{name}-setup-r{replicas}"
    for node in PLACED[name]:
        doc["nodes"][node]["placement"], doc["nodes"][node]["replicas"] = "cluster", replicas
    return parse_manifest(doc, source=f"{name} on {replicas} replica(s) per node")


def setup_once(c: LocalCluster, sp: Path, name: str, n: int) -> dict:
    c0 = cpu_seconds(c)
    s = FrameDispatcher(c.url, ClusterOptions(), local_renderer=True).open(
        sp, placed(name, n), RenderSettings(spp=1, seed=0, threads=1))
    try:
        phases = dict(s.wait_ready())
        report = dict(s.report.get("lighting", {}))
    finally:
        s.close()
    c1 = cpu_seconds(c)
    workers = sum(c1[k] - c0[k] for k in c0 if k.startswith("w"))
    return {"setup": phases["lighting setup"], "parse": phases.get("scene parsing", 0.0), "cpu": workers,
            "report": report}


def parts(sp: Path, name: str) -> dict[str, float]:
    """CPU-bound parts of the setup of ``name``'s heavy node, measured in this process on one thread
    (setup_threads 1): what the replicas share (parallel) and what one replica does (serial)."""
    from lightnet.distribution.codec import Header, decode, encode
    from lightnet.lighting.photons.knn import PhotonTree

    def wire(arrays: dict) -> dict:
        return decode(encode(Header("data", name, "node", "state"), arrays), 1 << 30).arrays
    from lightnet.network import build_network
    from lightnet.scene import load_scene
    doc = copy.deepcopy(load_manifest(name).raw)
    for spec in doc["nodes"].values():
        if spec["op"] in ("photonmap", "irradiance_gradients"):
            spec.setdefault("params", {})["setup_threads"] = 1
    m = parse_manifest(doc, source=name)
    net = build_network(m, load_scene(sp), seed=0)
    out: dict[str, float] = {}
    for node in m.order():
        op = net.nodes[node]
        if m.nodes[node].op == "photonmap" and op.setup_tasks():
            t = time.perf_counter()
            res = [op.run_setup_task(i) for i in range(op.setup_tasks())]
            out["shoot"] = time.perf_counter() - t
            t = time.perf_counter()
            op.finish_setup(res)
            out["map"] = time.perf_counter() - t
            pre = op._pending
            rest = pre.rest
            t = time.perf_counter()
            PhotonTree(rest.position, rest._dir_pow)
            out["tree"] = time.perf_counter() - t
            t = time.perf_counter()
            PhotonTree.from_tables(rest.position, rest._dir_pow, wire(rest.tree.tables()))
            out["tree fetch"] = time.perf_counter() - t
            t = time.perf_counter()
            vals = [op.run_setup_task(i) for i in range(op.setup_tasks())]
            out["slices"] = time.perf_counter() - t
            t = time.perf_counter()
            op.finish_setup(vals)
            out["sites"] = time.perf_counter() - t
            # The last commit's build-once state: the map (float32 positions), the values and
            # normals, both trees' tables; fetched = decoded and both trees adopted.
            pc = op.precomputed
            t = time.perf_counter()
            got = wire({"position": op.map.position.astype("float32"), "dir_pow": op.map._dir_pow,
                        "normal": pc.normal, "flux": pc.flux,
                        **{f"rest_{k}": v for k, v in rest.tree.tables().items()},
                        **{f"site_{k}": v for k, v in pc.tree.tables().items()}})
            PhotonTree.from_tables(rest.position, rest._dir_pow, {k[5:]: v for k, v in got.items() if k[:5] == "rest_"})
            PhotonTree.from_tables(pc.position, pc.normal, {k[5:]: v for k, v in got.items() if k[:5] == "site_"})
            out["state fetch"] = time.perf_counter() - t
            out["values MB"] = sum(v["flux"].nbytes for v in vals) / 1e6
        elif m.nodes[node].op == "irradiance_gradients":
            t = time.perf_counter()
            n, rec, rounds = op.setup_tasks(), 0.0, 0
            out["prepass"] = time.perf_counter() - t
            while n:
                t = time.perf_counter()
                res = [op.run_setup_task(i) for i in range(n)]
                rec += time.perf_counter() - t
                op.finish_setup(res)
                rounds += 1
                n = op.setup_tasks() if op.more_setup() else 0
            out["records"] = rec
            out["rounds"] = out["prepass"] + op.stats["setup_seconds"] - rec   # pre-pass, site picks, octrees
        else:
            op.setup()
    net.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--networks", nargs="+", default=["photon-gi", "gi"], choices=sorted(PLACED))
    ap.add_argument("--repeat", type=int, default=2, help="sessions per configuration (the fastest counts)")
    a = ap.parse_args()
    counts = sorted({int(x) for x in a.workers.split(",") if x.strip()})
    sp = scene_copy(a.size)
    best: dict[tuple[str, int], dict] = {}
    t0 = time.perf_counter()
    with LocalCluster(workers=max(counts)) as c:
        for _ in range(a.repeat):   # interleaved, so load changes hit every configuration alike
            for net in a.networks:
                for n in counts:
                    got = setup_once(c, sp, net, n)
                    if (net, n) not in best or got["setup"] < best[net, n]["setup"]:
                        best[net, n] = got
    print(f"\nlighting setup, Cornell box {a.size}x{a.size}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}, best of {a.repeat} ({time.perf_counter() - t0:.0f} s in all); seconds\n")
    print(f"{'network':12s}{'workers':>8s}{'setup':>9s}{'parse':>8s}{'workers CPU':>13s}   per replica: ran/tasks, "
          "rounds, built/adopted")
    for net in a.networks:
        for n in counts:
            row = best[net, n]
            reps = " ".join(f"{k}={'+'.join(map(str, v.get('ran_rounds') or [v.get('ran', 0)]))}/{v.get('tasks', 0)},"
                            f"r{v.get('rounds', 0)},"
                            f"b{v.get('built', 0)}a{v.get('adopted', 0)}"
                            for k, v in sorted(row["report"].items()) if v.get("tasks"))
            print(f"{net:12s}{n:8d}{row['setup']:9.3f}{row['parse']:8.3f}{row['cpu']:13.3f}   {reps}")
    print("\nPROJECTION (not measured: the heavy node's setup on n replicas from its parts, measured here on one "
          "thread;\n before = the photon map built once and fetched / the whole cache on every replica; "
          "after = this change)")
    for net in a.networks:
        q = parts(sp, net)
        print(f"  {net}: " + ", ".join(f"{k} {v:.3f}" for k, v in q.items()))
        if "shoot" in q:
            # before: the last commit (one replica builds map + values + trees, the others fetch it);
            # after: every replica builds the map and trees, the slices are shared.
            build = q["map"] + q["slices"] + q["sites"]
            before = lambda n: q["shoot"] / n + build + (q["state fetch"] if n > 1 else 0)   # noqa: E731
            after = lambda n: q["shoot"] / n + q["map"] + q["slices"] / n + q["sites"]        # noqa: E731
            cpu_b = lambda n: q["shoot"] + build + (n - 1) * q["state fetch"]                # noqa: E731
            cpu_a = lambda n: q["shoot"] + n * (q["map"] + q["sites"]) + q["slices"]         # noqa: E731
            # One replica builds the rest's tree, the others wait for it, then fetch its tables.
            print("    (sharing the tree instead of building it on every replica: wall + tree fetch, CPU "
                  + ", ".join(f"{n}: {cpu_a(n) - (n - 1) * (q['tree'] - q['tree fetch']):.3f}" for n in (2, 8, 64))
                  + " s)")
        if "records" in q:
            before = lambda n: q["rounds"] + q["records"]                            # noqa: E731
            after = lambda n: q["rounds"] + q["records"] / n                         # noqa: E731
            cpu_b, cpu_a = (lambda n: n * (q["rounds"] + q["records"])), (lambda n: n * q["rounds"] + q["records"])
        for n in (1, 2, 8, 64):
            print(f"    {n:3d} replicas: wall {before(n):7.3f} -> {after(n):7.3f} s   CPU of all replicas "
                  f"{cpu_b(n):8.3f} -> {cpu_a(n):7.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
