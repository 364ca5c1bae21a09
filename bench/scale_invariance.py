"""Render the caustics scene scaled by several factors (all lengths, radiance unchanged) with the
presets and print each image's mean and RMSE against the unit scene's, with setup and render times.

    python bench/scale_invariance.py --size 48 --spp 4 --networks caustics,photon-gi,gi --scales 0.001,100,10000
    python bench/scale_invariance.py --world-radii ...   # the presets' old world radii, for comparison
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
import tests_on_path  # noqa: E402,F401  (tests/ on sys.path: the test helpers)
from helpers.scaled_scenes import scale_scene_doc  # noqa: E402  (one scaling for the test and this bench)


def scaled_scene(doc: dict, s: float, size: int, folder: Path):
    d = scale_scene_doc(doc, s)
    d["camera"]["width"] = d["camera"]["height"] = size
    p = folder / f"scene_{s:g}.yaml"
    p.write_text(yaml.safe_dump(d))
    return load_scene(p)


def manifest(name: str, world_radii: bool):
    m = load_manifest(name)
    if not world_radii:
        return m
    doc = copy.deepcopy(m.raw)
    for node in doc["nodes"].values():
        if node["op"] == "photonmap":
            node["params"]["max_radius"] = 0.05 if node["params"].get("map") == "caustic" else 0.2
    return parse_manifest(doc)


def render(scene, m, spp: int):
    net = build_network(m, scene)
    t = time.perf_counter()
    net.setup()
    ts = time.perf_counter() - t
    r = Renderer(scene, net, RenderSettings(spp=spp)).render()
    net.close()
    return r.image, ts, r.seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "examples/caustics/scene.yaml"))
    ap.add_argument("--size", type=int, default=48)
    ap.add_argument("--spp", type=int, default=4)
    ap.add_argument("--networks", default="caustics,photon-gi,gi")
    ap.add_argument("--scales", default="0.001,100,1000,10000")
    ap.add_argument("--world-radii", action="store_true", help="photon maps with max_radius 0.05 / 0.2 world units")
    a = ap.parse_args(argv)
    doc = yaml.safe_load(Path(a.scene).read_text())
    scales = [float(x) for x in a.scales.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        scenes = {s: scaled_scene(doc, s, a.size, Path(tmp)) for s in [1.0] + scales}
        for name in a.networks.split(","):
            m = manifest(name, a.world_radii)
            base, ts, tr = render(scenes[1.0], m, a.spp)
            print(f"{name} x1: mean {np.round(base.mean(axis=(0, 1)), 5)}  setup {ts:.2f}s render {tr:.2f}s", flush=True)
            for s in scales:
                img, ts, tr = render(scenes[s], m, a.spp)
                rel = img.mean(axis=(0, 1)) / base.mean(axis=(0, 1)) - 1
                rmse = np.sqrt(((img - base) ** 2).mean())
                print(f"  x{s:g}: mean {np.round(rel * 100, 2)} %  RMSE {rmse:.4f}  setup {ts:.2f}s render {tr:.2f}s",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
