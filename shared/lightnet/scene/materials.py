"""Material table as arrays indexed by material id, so bundles look materials up vectorized.

``kind``, ``albedo``, ``ior`` and ``twosided`` are what every op reads for the three kinds all ops
draw (diffuse, mirror, dielectric: their codes and arrays are unchanged, so are their images);
``params`` holds each material's BSDF-library parameter row (scene/bsdfs/kinds.py) for the kinds
only the library draws (conductor, roughconductor, roughdielectric, plastic, phong).
"""

from __future__ import annotations

import numpy as np

from .bsdfs import kinds, parameter_row
from .bsdfs.kinds import DIELECTRIC, DIFFUSE, FIRST_LIBRARY_KIND, MIRROR  # noqa: F401  (re-exported)
from .description import MaterialDesc

_CODES = kinds.CODES


def _row(m: MaterialDesc) -> np.ndarray:
    if m.type in ("diffuse", "mirror"):
        return parameter_row(m.type, reflectance=m.reflectance, twosided=m.twosided)
    if m.type == "dielectric":
        return parameter_row(m.type, ior=m.ior)
    return parameter_row(m.type, reflectance=m.reflectance, specular_reflectance=m.specular_reflectance,
                         specular_transmittance=m.specular_transmittance, eta=m.eta, k=m.k, alpha=m.alpha,
                         distribution=m.distribution, ior=m.ior, exponent=m.exponent, nonlinear=m.nonlinear,
                         twosided=m.twosided)


class MaterialTable:
    """Every material of a scene as arrays, row i the material of id i."""

    def __init__(self, mats: list[MaterialDesc]):
        self.names = [m.name for m in mats]
        self.kind = np.array([_CODES[m.type] for m in mats], dtype=np.int8)
        self.albedo = np.array([m.reflectance for m in mats], dtype=np.float64).reshape(-1, 3)
        self.ior = np.array([m.ior for m in mats], dtype=np.float64)
        self.twosided = np.array([m.twosided for m in mats], dtype=bool)
        self.params = np.array([_row(m) for m in mats], dtype=np.float64).reshape(-1, kinds.N_PARAMS)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def library_kinds(self) -> list[tuple[str, str]]:
        """(material name, kind) of each material only the BSDF library draws."""
        return [(n, kinds.NAMES[int(k)]) for n, k in zip(self.names, self.kind) if k >= FIRST_LIBRARY_KIND]
