"""Caustic accuracy of a photon-map render against a high-spp path-traced reference (issue 13,
item 3): relative error of every 8x8-pixel block of the caustic region (floor pixels within
``--radius`` of the glass sphere's caustic centre) and of the ceiling, and the 10-90 % width of
the caustic's edge along the image row through its centre, in pixels. Prints numbers; with
``--figure`` also writes the signed block-error map as a PNG.

    python bench/caustic_accuracy.py test.exr reference.exr [--scene examples/caustics/scene.yaml]
        [--direct direct.exr]   # a direct-only image of high spp: the edge is measured on test -
                                # direct and reference - direct (the caustic alone)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from lightnet.io import read_exr
from lightnet.scene import load_scene
from lightnet.scene.description import load_scene_file
from lightnet.scene.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
CAUSTIC_CENTRE = np.array([0.484, -1.0, 0.484])   # light centre through the glass sphere's centre, on the floor


def pixel_hits(scene):
    """Per pixel centre: the shape index it sees and the hit point."""
    cam = scene.camera
    W, H = cam.width, cam.height
    px, py = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    o, d = cam.generate_rays(px.ravel(), py.ravel())
    h = scene.tracer.intersect(o, d)
    return h.shape.reshape(H, W), h.position.reshape(H, W, 3), h.hit.reshape(H, W)


def blocks(img, b=8):
    H, W = img.shape[:2]
    H8, W8 = H // b * b, W // b * b
    return img[:H8, :W8].reshape(H8 // b, b, W8 // b, b, *img.shape[2:]).mean(axis=(1, 3))


def edge_width(profile: np.ndarray) -> float:
    """10-90 % width (pixels) of the falling edges on both sides of the profile's peak, averaged."""
    i = int(np.argmax(profile))
    widths = []
    for side in (profile[i::-1], profile[i:]):
        hi, lo = side[0], side[-max(3, len(side) // 5):].mean()
        if hi <= lo:
            continue
        x = np.arange(len(side))
        f = (side - lo) / (hi - lo)
        a = np.argmax(f < 0.9)       # first sample below 90 %
        c = np.argmax(f < 0.1)       # first below 10 %
        # Linear interpolation of the crossings.
        xa = x[a - 1] + (f[a - 1] - 0.9) / max(f[a - 1] - f[a], 1e-12) if a > 0 else 0.0
        xc = x[c - 1] + (f[c - 1] - 0.1) / max(f[c - 1] - f[c], 1e-12) if c > 0 else 0.0
        widths.append(xc - xa)
    return float(np.mean(widths)) if widths else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("test")
    ap.add_argument("reference")
    ap.add_argument("--scene", default=str(ROOT / "examples/caustics/scene.yaml"))
    ap.add_argument("--direct", default=None, help="direct-only image (high spp) for the edge profile")
    ap.add_argument("--radius", type=float, default=0.25, help="caustic region: floor within this of its centre")
    ap.add_argument("--block", type=int, default=8)
    ap.add_argument("--coverage", type=float, default=0.75, help="a block counts when this share of it is in the region")
    ap.add_argument("--figure", default=None, help="PNG of the signed block errors (red: too bright)")
    a = ap.parse_args(argv)
    test, ref = read_exr(a.test)[0], read_exr(a.reference)[0]
    desc = load_scene_file(a.scene)
    desc.camera.width, desc.camera.height = test.shape[1], test.shape[0]
    scene = Scene(desc, source=a.scene)
    shape, pos, hit = pixel_hits(scene)
    names = scene.shape_names
    floor = hit & (shape == names.index("floor"))
    ceiling = hit & (shape == names.index("ceiling"))
    caustic = floor & (np.linalg.norm(pos - CAUSTIC_CENTRE, axis=2) < a.radius)
    lum = lambda im: im @ np.array([0.2126, 0.7152, 0.0722])   # noqa: E731
    bt, br = blocks(lum(test), a.block), blocks(lum(ref), a.block)
    rel = bt / np.maximum(br, 1e-9) - 1
    print(f"{a.test} against {a.reference} ({test.shape[1]}x{test.shape[0]}, {a.block}x{a.block} blocks):")
    print(f"  image mean {np.round(test.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)) * 100 - 100, 3)} %  "
          f"RMSE {np.sqrt(((test - ref) ** 2).mean()):.5f}")
    for name, mask in (("caustic region", caustic), ("ceiling", ceiling)):
        full = blocks(mask.astype(float), a.block) >= a.coverage
        if not full.any():
            print(f"  {name}: no block")
            continue
        e = rel[full]
        print(f"  {name}: {full.sum()} blocks  mean {e.mean() * 100:+.2f} %  |err| p50 {np.median(np.abs(e)) * 100:.2f} %"
              f"  p95 {np.quantile(np.abs(e), 0.95) * 100:.2f} %  worst {np.abs(e).max() * 100:.2f} %  "
              f"within 2 %: {np.mean(np.abs(e) < 0.02) * 100:.0f} %")
    # Edge: the row through the caustic centre's pixel, 3 rows averaged, across the floor.
    cy, cx = np.unravel_index(np.argmin(np.where(floor, np.linalg.norm(pos - CAUSTIC_CENTRE, axis=2), np.inf)),
                              floor.shape)
    rows = slice(max(cy - 1, 0), cy + 2)
    sub = (lambda im: im - read_exr(a.direct)[0]) if a.direct else (lambda im: im)
    pt, pr = lum(sub(test))[rows].mean(axis=0), lum(sub(ref))[rows].mean(axis=0)
    lo, hi = max(cx - 20, 0), min(cx + 21, test.shape[1])
    wt, wr = edge_width(pt[lo:hi]), edge_width(pr[lo:hi])
    print(f"  caustic edge (row {cy}, columns {lo}..{hi - 1}): 10-90 % width {wt:.2f} px against the "
          f"reference's {wr:.2f} px ({wt - wr:+.2f} px)")
    if a.figure:
        from lightnet.io import write_png
        s = np.clip(rel / 0.05, -1, 1)
        img = np.stack([np.clip(s, 0, 1), np.zeros_like(s), np.clip(-s, 0, 1)], axis=2)
        img = np.repeat(np.repeat(img, a.block, 0), a.block, 1)
        write_png(a.figure, img, 0.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
