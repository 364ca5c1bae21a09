"""Digests of small embedded renders, to show that a refactor left images bit-identical.

    python bench/image_digests.py --write before.json    # on the old code
    python bench/image_digests.py --check before.json    # on the new code: lists what changed

Every preset network renders both examples at 48x48, 4 spp, with AOVs, so each op's own output
is covered, not only the sum. A changed digest prints the largest absolute difference too.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import tempfile

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "shared"))
import tests_on_path  # noqa: E402,F401  (tests/ on sys.path: the test helpers)

from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402
from helpers.scene_docs import CAUSTICS, CORNELL, scene_file  # noqa: E402

SCENES = {"cornell-box": CORNELL, "caustics": CAUSTICS}
PRESETS = ("direct", "pathtrace", "caustics", "gi", "photon-gi")
SIZE = 48


def renders():
    tmp = Path(tempfile.mkdtemp(prefix="digests-"))
    for sname, path in SCENES.items():
        scene = load_scene(scene_file(tmp, SIZE, f"{sname}.yaml", src=path))
        for preset in PRESETS:
            net = build_network(load_manifest(preset), scene)
            net.setup()
            res = Renderer(scene, net, RenderSettings(spp=4, seed=3, tile_size=16, threads=2, aovs=True)).render()
            layers = {"image": res.image, **{f"aov:{k}": v for k, v in sorted(res.aovs.items())}}
            for lname, arr in layers.items():
                yield f"{sname}/{preset}/{lname}", arr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path)
    g.add_argument("--check", type=Path)
    a = ap.parse_args()
    digests, arrays = {}, {}
    for name, arr in renders():
        digests[name] = hashlib.sha256(np.ascontiguousarray(arr, dtype=np.float64).tobytes()).hexdigest()
        arrays[name] = arr
    if a.write:
        a.write.write_text(json.dumps(digests, indent=1))
        np.savez_compressed(a.write.with_suffix(".npz"), **{k.replace("/", "|"): v for k, v in arrays.items()})
        print(f"{len(digests)} digests written to {a.write}")
        return 0
    old = json.loads(a.check.read_text())
    npz = a.check.with_suffix(".npz")
    ref = np.load(npz) if npz.exists() else None
    changed = [k for k in old if digests.get(k) != old[k]]
    for k in sorted(set(digests) - set(old)):
        print(f"new layer {k}")
    for k in changed:
        if k not in digests:
            print(f"missing {k}")
            continue
        diff = ""
        if ref is not None:
            d = np.abs(arrays[k] - ref[k.replace("/", "|")])
            diff = f" max |diff| {d.max():.3g}, mean {d.mean():.3g} (image mean {np.abs(ref[k.replace('/', '|')]).mean():.3g})"
        print(f"CHANGED {k}{diff}")
    print(f"{len(old) - len(changed)}/{len(old)} layers bit-identical")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
