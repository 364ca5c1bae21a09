"""Scenes for the gi convergence and bias checks (issue 22): a diffuse sphere resting on a floor
under an area light (the contact shadow and the floor-wall corner that irradiance caches
over-brighten), and the block error measures the checks use. No pytest here, so
bench/gi_convergence.py uses it too (bench/tests_on_path.py)."""

from __future__ import annotations

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def sphere_on_floor_doc(width: int = 64, height: int | None = None, ball: str = "grey") -> dict:
    """A white floor and back wall, a grey diffuse sphere of radius 0.35 touching the floor at the
    origin's foot, and a square area light above it, slightly to the side (so the contact shadow
    and the sphere's shadow both fall in view). ``ball``: ``grey`` (diffuse) or ``mirror``."""
    return {
        "camera": {"look_at": {"origin": [0.0, 0.35, 2.6], "target": [0.0, -0.35, 0.0]}, "fov": 45,
                   "width": width, "height": height or width},
        "materials": {"white": {"type": "diffuse", "reflectance": [0.8, 0.8, 0.8]},
                      "grey": {"type": "diffuse", "reflectance": [0.6, 0.55, 0.5]},
                      "mirror": {"type": "mirror", "reflectance": [0.95, 0.95, 0.95]}},
        "shapes": [
            {"name": "floor", "type": "rectangle", "material": "white",
             "to_world": [[2, 0, 0, 0], [0, 0, 2, -0.7], [0, -2, 0, 0], [0, 0, 0, 1]]},
            {"name": "back", "type": "rectangle", "material": "white",
             "to_world": [[2, 0, 0, 0], [0, 2, 0, 1.3], [0, 0, 2, -1.2], [0, 0, 0, 1]]},
            {"name": "ball", "type": "sphere", "material": ball, "center": [0.0, -0.35, 0.0], "radius": 0.35},
            {"name": "light", "type": "rectangle", "material": "white",
             "emitter": {"type": "area", "radiance": [12.0, 12.0, 12.0]},
             "to_world": [[0.3, 0, 0, 0.4], [0, 0, -0.3, 1.2], [0, 0.3, 0, 0.3], [0, 0, 0, 1]]},
        ],
    }


def block_errors(img: np.ndarray, ref: np.ndarray, block: int = 8, blur: bool = True) -> np.ndarray:
    """Signed relative error of 8x8-pixel block means (luminance), blurred 3x3 when ``blur``
    (the issue's measure, as bench/equal_quality.py computes it: low-frequency error, blotches
    and bias, apart from pixel noise)."""
    H, W = (img.shape[0] // block) * block, (img.shape[1] // block) * block

    def means(a):
        return (a[:H, :W] @ LUMINANCE).reshape(H // block, block, W // block, block).mean(axis=(1, 3))

    bt, br = means(img), means(ref)
    rel = bt / np.maximum(br, 1e-6 * max(float(br.max()), 1e-30)) - 1
    if blur:
        pad = np.pad(rel, 1, mode="edge")
        rel = sum(pad[i:i + rel.shape[0], j:j + rel.shape[1]] for i in range(3) for j in range(3)) / 9
    return rel


def block_p95(img: np.ndarray, ref: np.ndarray) -> float:
    """p95 of |block error| (blurred 3x3), in the units of a fraction (0.05 = 5 %)."""
    e = block_errors(img, ref)
    return float(np.nanquantile(np.abs(e), 0.95))
