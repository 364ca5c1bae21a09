"""Compile lightnet's numba kernels ahead of the first render: into NUMBA_CACHE_DIR at image build
time, or beside the code at install (``--beside-code``, scripts/setup.sh).

A fresh container or checkout then loads compiled kernels instead of compiling them on its first
frame (about 10 s for pathtrace, 19 s for gi). Renders every preset on tiny copies (8x8, 1 spp) of the example scenes:
the Cornell box (diffuse only) and the caustics scene (glass and mirror, so the specular and
caustic-photon kernels compile too). Usage: python warm_numba_cache.py EXAMPLES_DIR [--beside-code]
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

from lightnet.cli import main as lightnet
from lightnet.network.presets import preset_names
from lightnet.scene.obj_loader import parse_obj


def tiny_copy(scene: Path, out_dir: Path) -> Path:
    doc = yaml.safe_load(scene.read_text())
    doc["camera"]["width"] = doc["camera"]["height"] = 8
    out = out_dir / f"{scene.parent.name}.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


def main(examples: Path, beside_code: bool = False) -> int:
    if not os.environ.get("NUMBA_CACHE_DIR") and not beside_code:
        print("warm_numba_cache: NUMBA_CACHE_DIR is not set; kernels would be cached beside the code",
              file=sys.stderr)
        return 2
    scenes = [examples / "cornell-box" / "scene.yaml", examples / "caustics" / "scene.yaml"]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for scene in scenes:
            small = tiny_copy(scene, Path(tmp))
            for net in preset_names():
                t = time.perf_counter()
                rc = lightnet(["render", str(small), "--network", net, "--spp", "1", "--threads", "1",
                               "--tile-size", "8", "-q", "-o", str(Path(tmp) / f"{net}.exr")])
                if rc:
                    return rc
                print(f"warm_numba_cache: {scene.parent.name} {net}: {time.perf_counter() - t:.1f}s", flush=True)
        t = time.perf_counter()  # the OBJ reader's kernel: else a scene upload's first mesh compiles it
        parse_obj(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
        print(f"warm_numba_cache: OBJ reader: {time.perf_counter() - t:.1f}s", flush=True)
        print(f"warm_numba_cache: {time.perf_counter() - t0:.1f}s in all", flush=True)
    return 0


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--beside-code"]
    sys.exit(main(Path(args[0] if args else "examples"), beside_code="--beside-code" in sys.argv[1:]))
