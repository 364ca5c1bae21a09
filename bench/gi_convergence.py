"""Does gi converge? Block error and bias of networks against a high-spp reference (issue 22).

usage: python bench/gi_convergence.py [--scene cornell|caustics|sponza|ball|mirror-ball] [--size 64]
           [--spp 16,64] [--seeds 2] [--nets gi,photon-gi,pathtrace] [--ref-spp 4096] [--pt-spp 256]
           [--set indirect.M=12 ...] [--threads N]

For every network and spp: the 8x8-block p95 of the relative error (blurred 3x3; the mean of the
per-seed p95s), RMSE, and the systematic part, the largest |block error| of the image averaged
over the seeds (unblurred), with the block where it sits. pathtrace is measured at --pt-spp. The
reference is full.exr for the Cornell box (box-averaged down to --size when 256 is a multiple of it); elsewhere a pathtrace.yaml render at
--ref-spp (seed 9999), cached under /tmp/work/gi-conv-refs. ``--set node.param=value`` overrides a
manifest parameter (YAML value) of every network that has that node. Sponza (../shared/scenes, its own camera and light) is drawn with every material diffuse. Numbers only.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path

import numpy as np
import yaml

import tests_on_path  # noqa: F401  (tests/ on sys.path: helpers.gi_scenes)
from helpers.gi_scenes import block_errors, block_p95, sphere_on_floor_doc
from helpers.scene_docs import CAUSTICS, CORNELL, SCENES, reference, scene_doc
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import Scene, load_scene_file, parse_scene

REFS = Path("/tmp/work/gi-conv-refs")


def load(name: str, size: int) -> Scene:
    if name == "sponza":
        desc = load_scene_file(SCENES / "sponza" / "scene.xml")
        # Every material diffuse (its reflectance kept): direct, the photon maps and the cache
        # draw diffuse, mirror and glass only, and Sponza's reader now yields phong materials.
        for m in desc.materials.values():
            if m.type not in ("diffuse", "mirror", "dielectric"):
                m.type = "diffuse"
    else:
        doc = {"cornell": lambda: scene_doc(CORNELL, size), "caustics": lambda: scene_doc(CAUSTICS, size),
               "ball": lambda: sphere_on_floor_doc(size), "mirror-ball": lambda: sphere_on_floor_doc(size, ball="mirror")}
        folder = {"cornell": CORNELL.parent, "caustics": CAUSTICS.parent}.get(name, Path("/tmp"))
        desc = parse_scene(doc[name](), folder)
    desc.camera.width = desc.camera.height = size
    return Scene(desc)


def manifest(net: str, sets: list[str]):
    m = load_manifest(net)
    doc = copy.deepcopy(m.raw)
    for s in sets:
        key, val = s.split("=", 1)
        node, param = key.split(".", 1)
        if node in doc["nodes"]:
            doc["nodes"][node].setdefault("params", {})[param] = yaml.safe_load(val)
    return parse_manifest(doc)


def render(scene: Scene, man, spp: int, seed: int, threads: int):
    net = build_network(man, scene, seed=seed)
    t0 = time.perf_counter()
    net.setup()
    ts = time.perf_counter() - t0
    res = Renderer(scene, net, RenderSettings(spp=spp, seed=seed, threads=threads)).render()
    stats = getattr(net.nodes.get("indirect"), "stats", {})
    net.close()
    return res.image, ts, res.seconds, stats


def the_reference(name: str, size: int, spp: int, threads: int) -> np.ndarray:
    if name == "cornell" and 256 % size == 0:
        # A box-filtered pixel of a size x size image is the mean of its (256/size)^2 reference pixels.
        f = 256 // size
        return reference("full").reshape(size, f, size, f, 3).mean(axis=(1, 3))
    REFS.mkdir(parents=True, exist_ok=True)
    path = REFS / f"{name}-{size}-{spp}.npy"
    if path.exists():
        return np.load(path)
    t = time.perf_counter()
    img = render(load(name, size), load_manifest("pathtrace"), spp, 9999, threads)[0]
    np.save(path, img)
    print(f"reference {path} ({spp} spp pathtrace.yaml, {time.perf_counter() - t:.1f}s)", flush=True)
    return img


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="cornell")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--spp", default="16,64")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--nets", default="gi,pathtrace")
    ap.add_argument("--ref-spp", type=int, default=4096)
    ap.add_argument("--pt-spp", type=int, default=256)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--save-ref", default=None, help="write the reference here as float32 .npy (tests/data)")
    ap.add_argument("--maps", action="store_true", help="also print the seed-mean block error map (%%)")
    a = ap.parse_args()
    ref = the_reference(a.scene, a.size, a.ref_spp, a.threads)
    if a.save_ref:
        np.save(a.save_ref, ref.astype(np.float32))
    scene = load(a.scene, a.size)
    print(f"{a.scene} {a.size}x{a.size}, {a.seeds} seeds, overrides {a.set or 'none'}")
    for net in a.nets.split(","):
        man = manifest(net, a.set)
        spps = [a.pt_spp] if net == "pathtrace" else [int(s) for s in a.spp.split(",")]
        for spp in spps:
            imgs, p95s, rm, secs, st = [], [], [], [], {}
            for seed in range(a.seeds):
                img, ts, tr, st = render(scene, man, spp, seed, a.threads)
                imgs.append(img)
                p95s.append(block_p95(img, ref))
                rm.append(float(np.sqrt(np.mean((img - ref) ** 2))))
                secs.append(ts + tr)
            bias = block_errors(np.mean(imgs, axis=0), ref, blur=False)
            worst = np.unravel_index(np.nanargmax(np.abs(bias)), bias.shape)
            rec = f" records {st.get('records')}" if st else ""
            print(f"  {net:10s} {spp:4d} spp  block p95 {np.mean(p95s) * 100:5.2f} %  rmse {np.mean(rm):.5f}  "
                  f"seed-mean worst block {bias[worst] * 100:+6.2f} % at {tuple(int(i) for i in worst)}  "
                  f"({np.mean(secs):.2f}s/seed){rec}", flush=True)
            if a.maps:
                print(np.array2string(np.round(bias * 100, 1), max_line_width=200))


if __name__ == "__main__":
    main()
