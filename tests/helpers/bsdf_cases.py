"""BSDF parameter cases shared by the tests/test_bsdf_*.py files: (id, kind, parameter_row kwargs)."""

from __future__ import annotations

import numpy as np

from lightnet.scene import bsdfs

CASES = [
    ("diffuse", "diffuse", dict(reflectance=0.7)),
    ("roughconductor-ggx-0.2", "roughconductor", dict(alpha=0.2, eta=bsdfs.CONDUCTORS["Au"][0], k=bsdfs.CONDUCTORS["Au"][1])),
    ("roughconductor-ggx-0.6", "roughconductor", dict(alpha=0.6)),
    ("roughconductor-beckmann-0.2", "roughconductor", dict(alpha=0.2, distribution="beckmann")),
    ("roughconductor-beckmann-0.6", "roughconductor", dict(alpha=0.6, distribution="beckmann",
                                                           eta=bsdfs.CONDUCTORS["Cu"][0], k=bsdfs.CONDUCTORS["Cu"][1])),
    ("roughdielectric-ggx-0.3", "roughdielectric", dict(alpha=0.3, ior=1.5)),
    ("roughdielectric-beckmann-0.5", "roughdielectric", dict(alpha=0.5, ior=1.33, distribution="beckmann")),
    ("plastic", "plastic", dict(reflectance=0.6, ior=1.5)),
    ("plastic-nonlinear", "plastic", dict(reflectance=(0.8, 0.3, 0.1), ior=1.6, nonlinear=True)),
    ("roughplastic-ggx-0.3", "roughplastic", dict(reflectance=0.6, ior=1.5, alpha=0.3, distribution="ggx")),
    ("roughplastic-beckmann-0.15", "roughplastic", dict(reflectance=(0.7, 0.4, 0.1), ior=1.6, alpha=0.15,
                                                        distribution="beckmann", nonlinear=True)),
    ("phong-20", "phong", dict(reflectance=0.4, specular_reflectance=0.5, exponent=20.0)),
    ("phong-3", "phong", dict(reflectance=0.2, specular_reflectance=0.7, exponent=3.0)),
]

# Viewer directions: near normal, oblique, grazing; the dielectric also from inside.
WO = {"normal": (0.05, 0.02, 1.0), "oblique": (0.6, 0.2, 0.5), "grazing": (0.95, 0.0, 0.12)}
WO_INSIDE = {"inside": (0.3, -0.2, -0.8)}


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def viewers(kind: str) -> dict:
    return {**WO, **WO_INSIDE} if kind == "roughdielectric" else WO


def row_and_code(kind: str, kwargs: dict):
    return bsdfs.parameter_row(kind, **kwargs), bsdfs.CODES[kind]
