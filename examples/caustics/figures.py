"""Validation figures and numbers for docs/photonmap.md.

usage: python examples/caustics/figures.py TEST.exr REFERENCE.exr SCENE.yaml OUT_PREFIX [--no-reference-png]
Writes OUT_PREFIX-test.png, OUT_PREFIX-reference.png (unless --no-reference-png: a reference that
is not ours is not copied), OUT_PREFIX-diff.png (signed difference, blue = too dark, red = too
bright) and OUT_PREFIX-bias.png (the same blurred 9x9, so noise averages out and bias remains),
and prints image means, RMSE and the mean error near creases (where surfaces meet) and elsewhere.
"""

from __future__ import annotations

import argparse

import numpy as np
from PIL import Image
from scipy.ndimage import uniform_filter
from scipy.spatial import cKDTree

from lightnet.io import read_exr, write_png
from lightnet.scene import load_scene


def signed_png(path: str, d: np.ndarray, scale: float) -> None:
    v = np.clip(d / scale, -1, 1)
    rgb = np.stack([1 - np.maximum(-v, 0), 1 - np.abs(v), 1 - np.maximum(v, 0)], axis=-1)
    Image.fromarray((rgb * 255 + 0.5).astype(np.uint8)).save(path, optimize=True)


def primary_hits(scene):
    cam = scene.camera
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    o, d = cam.generate_rays(xs.ravel() + 0.5, ys.ravel() + 0.5)
    return scene.tracer.intersect(o, d)


def crease_distance(scene, h) -> np.ndarray:
    """Per pixel: distance from the surface point seen at the pixel centre to the nearest other shape."""
    cam = scene.camera
    o = h.position
    rng = np.random.default_rng(0)
    best = np.full(len(o), np.inf)
    for s in np.unique(scene.tri_shape):
        tris = scene.triangles[scene.tri_shape == s]
        area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1) / 2
        k = rng.choice(len(tris), 40_000, p=area / area.sum())
        u, v = rng.uniform(size=(2, 40_000))
        su = np.sqrt(u)
        pts = (tris[k, 0] * (1 - su)[:, None] + tris[k, 1] * (su * (1 - v))[:, None]
               + tris[k, 2] * (su * v)[:, None])
        dist, _ = cKDTree(pts).query(h.position, workers=1)
        other = h.shape != s
        best[other] = np.minimum(best[other], dist[other])
    best[~h.hit] = np.inf
    return best.reshape(cam.height, cam.width)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("test")
    p.add_argument("reference")
    p.add_argument("scene")
    p.add_argument("prefix")
    p.add_argument("--no-reference-png", action="store_true")
    p.add_argument("--scale", type=float, default=0.1, help="difference mapped to full colour")
    a = p.parse_args()
    t, r = read_exr(a.test)[0], read_exr(a.reference)[0]
    write_png(f"{a.prefix}-test.png", t, 0.0)
    if not a.no_reference_png:
        write_png(f"{a.prefix}-reference.png", r, 0.0)
    d = (t - r).mean(axis=2)
    signed_png(f"{a.prefix}-diff.png", d, a.scale)
    signed_png(f"{a.prefix}-bias.png", uniform_filter(d, 9), a.scale / 4)
    mt, mr = t.mean(axis=(0, 1)), r.mean(axis=(0, 1))
    print(f"mean test {np.round(mt, 5)} ref {np.round(mr, 5)} rel {np.round(mt / mr - 1, 5)}  "
          f"rmse {np.sqrt(np.mean((t - r) ** 2)):.5f}  rmse of the 9x9-blurred difference "
          f"{np.sqrt(np.mean(uniform_filter(t - r, (9, 9, 1)) ** 2)):.5f}")
    scene = load_scene(a.scene)
    h = primary_hits(scene)
    cd = crease_distance(scene, h)
    lum_t, lum_r = t.mean(axis=2), r.mean(axis=2)
    shape = h.shape.reshape(lum_t.shape)
    for i, name in enumerate(scene.shape_names):
        m = shape == i
        if m.sum() >= 50:
            print(f"seen on {name:14s} ({m.mean() * 100:5.1f}% of image): mean rel err "
                  f"{lum_t[m].mean() / lum_r[m].mean() - 1:+.5f}")
    for lo, hi in ((0, 0.05), (0.05, 0.2), (0.2, np.inf)):
        m = (cd >= lo) & (cd < hi)
        if m.any():
            print(f"pixels {lo:4.2f} <= distance to another surface < {hi:4.2f}: {m.mean() * 100:5.1f}% of image, "
                  f"mean rel err {lum_t[m].mean() / lum_r[m].mean() - 1:+.5f}, "
                  f"share of the image's total error {(lum_t[m] - lum_r[m]).sum() / lum_r.sum():+.5f}")


if __name__ == "__main__":
    main()
