"""Validation figures of networks/gi.yaml on the Cornell box for docs/irradiance-gradients.md.

usage: python bench/irradiance_figures.py [--spp 64] [--out docs/images]

Writes irradiance-error.png (where the error against full.exr is: per-pixel |error| and its 8x8
block mean, i.e. bias) and irradiance-records.png (the debug AOV: every cache record visible from
the camera as a dot over the image, colour = validity radius a*R), and prints the figures:
mean error per channel, RMSE (all pixels, and without the light and its 2-pixel border), records.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

from lightnet.io import read_exr  # noqa: E402
from lightnet.network import build_network, load_manifest  # noqa: E402
from lightnet.render import Renderer, RenderSettings  # noqa: E402
from lightnet.scene import load_scene  # noqa: E402

REF = REPO.parent / "shared" / "reference" / "cornell-box"


def srgb(img: np.ndarray) -> np.ndarray:
    x = np.clip(img, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def heat(x: np.ndarray) -> np.ndarray:
    """Values in [0, 1] to a black-red-yellow-white ramp."""
    x = np.clip(x, 0, 1)[..., None]
    return np.concatenate([np.clip(3 * x, 0, 1), np.clip(3 * x - 1, 0, 1), np.clip(3 * x - 2, 0, 1)], axis=-1)


def project(cam, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Film coordinates (px, py) of world points and their distance from the camera."""
    rot = cam.to_world[:3, :3]
    local = (p - cam.origin) @ np.linalg.inv(rot).T
    x, y = local[:, 0] / local[:, 2], local[:, 1] / local[:, 2]
    px = (1.0 - x / cam.tan_x) * cam.width / 2
    py = (1.0 - y / cam.tan_y) * cam.height / 2
    return px, py, np.linalg.norm(p - cam.origin, axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--out", default=str(REPO / "docs" / "images"))
    ap.add_argument("--scale", type=int, default=2, help="upscale of the PNGs")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = load_scene(REPO / "examples" / "cornell-box" / "scene.yaml")
    net = build_network(load_manifest("gi"), scene)
    net.setup()
    img = Renderer(scene, net, RenderSettings(spp=a.spp)).render().image
    ref = read_exr(REF / "full.exr")[0]
    emit = read_exr(REF / "emitters.exr")[0]

    err = img - ref
    rel = img.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)) - 1
    light = emit.max(axis=-1) > 0.01
    from scipy.ndimage import binary_dilation
    border = binary_dilation(light, iterations=2)
    se = (err ** 2).mean(axis=-1)
    print(f"gi.yaml {a.spp} spp: rmse {np.sqrt(se.mean()):.5f}  rmse without light+2px {np.sqrt(se[~border].sum() / se.size):.5f}"
          f"  share of squared error at the light's edge {se[border].sum() / se.sum():.2f}")
    print(f"mean error per channel {np.round(rel * 100, 3)} %  (test {img.mean(axis=(0, 1)).round(5)}, ref {ref.mean(axis=(0, 1)).round(5)})")
    ig = net.nodes["indirect"]
    print(f"records {len(ig.cache)}  stats {ig.stats}")

    # Error picture: |error| (clipped at 0.1) and the 8x8-block signed mean (bias: blue low, red high).
    h, w = se.shape
    absd = heat(np.abs(err).mean(axis=-1) / 0.1)
    b = 8
    blk = err.mean(axis=-1).reshape(h // b, b, w // b, b).mean(axis=(1, 3))
    blk = np.kron(blk, np.ones((b, b)))
    s = np.clip(blk / 0.02, -1, 1)[..., None]
    bias = np.concatenate([0.5 + 0.5 * np.clip(s, 0, 1), 0.5 - 0.5 * np.abs(s), 0.5 + 0.5 * np.clip(-s, 0, 1)], axis=-1)
    panel = np.concatenate([srgb(img), absd, bias], axis=1)
    pim = Image.fromarray((panel * 255).astype(np.uint8)).resize((3 * w * a.scale, h * a.scale), Image.NEAREST)
    pim.save(out / "irradiance-error.png", optimize=True)

    # Record positions over the image: the debug AOV, drawn from the cache after setup.
    rec = ig.cache.records
    px, py, dist = project(scene.camera, rec.position)
    d = rec.position - scene.camera.origin
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = scene.tracer.intersect(np.broadcast_to(scene.camera.origin, d.shape).copy(), d)
    visible = hits.hit & (hits.t >= dist * (1 - 1e-3)) & (px >= 0) & (px < w) & (py >= 0) & (py < h)
    base = Image.fromarray((srgb(img) * 0.6 * 255).astype(np.uint8)).resize((w * a.scale, h * a.scale), Image.BILINEAR)
    draw = ImageDraw.Draw(base)
    radius = ig.a * rec.R
    t = np.log(radius / radius.min()) / max(np.log(radius.max() / radius.min()), 1e-9)
    col = (heat(0.35 + 0.65 * t) * 255).astype(int)
    for i in np.nonzero(visible)[0]:  # drawing dots for a figure, not a hot path
        x, y = px[i] * a.scale, py[i] * a.scale
        draw.ellipse([x - 1.5, y - 1.5, x + 1.5, y + 1.5], fill=tuple(col[i]))
    base.save(out / "irradiance-records.png", optimize=True)
    print(f"{visible.sum()} of {len(rec)} records visible from the camera; wrote {out}/irradiance-error.png, "
          f"{out}/irradiance-records.png")


if __name__ == "__main__":
    sys.exit(main())
