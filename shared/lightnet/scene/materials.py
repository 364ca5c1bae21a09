"""Material table as arrays indexed by material id, so bundles look materials up vectorized."""

from __future__ import annotations

import numpy as np

from .description import MaterialDesc

DIFFUSE, MIRROR, DIELECTRIC = 0, 1, 2
_CODES = {"diffuse": DIFFUSE, "mirror": MIRROR, "dielectric": DIELECTRIC}


class MaterialTable:
    def __init__(self, mats: list[MaterialDesc]):
        self.names = [m.name for m in mats]
        self.kind = np.array([_CODES[m.type] for m in mats], dtype=np.int8)
        self.albedo = np.array([m.reflectance for m in mats], dtype=np.float64).reshape(-1, 3)
        self.ior = np.array([m.ior for m in mats], dtype=np.float64)
        self.twosided = np.array([m.twosided for m in mats], dtype=bool)

    def index(self, name: str) -> int:
        return self.names.index(name)
