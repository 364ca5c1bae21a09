"""The request bundle: many illumination requests as one struct of arrays."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass
class RequestBundle:
    """Illumination requests at diffuse surface points.

    Each row asks: what radiance leaves ``position`` toward ``wo`` because of this LightOp's light?
    ``normal`` is the unit surface normal on the side ``wo`` leaves from; ``sample_id`` names the
    camera sample (or photon, or record ray) and keys every random number drawn for the row.
    """

    position: np.ndarray   # (n,3) float64
    normal: np.ndarray     # (n,3) float64
    wo: np.ndarray         # (n,3) float64
    material: np.ndarray   # (n,) int32
    sample_id: np.ndarray  # (n,) uint64

    FIELDS = ("position", "normal", "wo", "material", "sample_id")
    DTYPES = {"position": np.float64, "normal": np.float64, "wo": np.float64,
              "material": np.int32, "sample_id": np.uint64}

    def __len__(self) -> int:
        return len(self.sample_id)

    def subset(self, index: np.ndarray | slice) -> "RequestBundle":
        return RequestBundle(*(getattr(self, f)[index] for f in self.FIELDS))

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "RequestBundle":
        return cls(**{f: np.ascontiguousarray(arrays[f], dtype=cls.DTYPES[f]) for f in cls.FIELDS})

    @classmethod
    def concat(cls, bundles: list["RequestBundle"]) -> "RequestBundle":
        return cls(*(np.concatenate([getattr(b, f) for b in bundles]) for f in cls.FIELDS))

    @classmethod
    def empty(cls) -> "RequestBundle":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int32), np.zeros(0, np.uint64))
