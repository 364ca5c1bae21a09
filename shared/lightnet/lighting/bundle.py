"""The request bundle: many illumination requests as one struct of arrays."""

from __future__ import annotations

from dataclasses import dataclass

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

    DTYPES = {"position": np.float64, "normal": np.float64, "wo": np.float64,
              "material": np.int32, "sample_id": np.uint64}
    FIELDS = tuple(DTYPES)
    # What a bundle from outside the process must satisfy before any kernel sees it. The kernels
    # index scene tables without bounds checks (numba), so an id out of range reads or writes past
    # an array; NaN or non-unit directions give plausible wrong radiance.
    INDEX_FIELDS = {"material": "materials"}      # field -> the table (see ``table_sizes``) it indexes
    FINITE_FIELDS = ("position", "normal", "wo")
    UNIT_FIELDS = ("normal", "wo")                # kernels build frames and cosines from them
    UNIT_TOLERANCE = 1e-3                         # | |v| - 1 | allowed (float32 hit normals pass)
    BOXED_FIELDS = ("position",)                  # surface points: inside the scene's box (``table_sizes``)

    def __len__(self) -> int:
        return len(self.sample_id)

    def subset(self, index: np.ndarray | slice) -> "RequestBundle":
        return RequestBundle(*(getattr(self, f)[index] for f in self.FIELDS))

    def arrays(self) -> dict[str, np.ndarray]:
        return {f: getattr(self, f) for f in self.FIELDS}

    def problems(self, tables: dict[str, int]) -> list[str]:
        """What is wrong with this bundle for tables of ``tables`` sizes, one line per field.

        ``tables`` maps a table name (``INDEX_FIELDS`` values) to its length, and ``"box"`` to the
        (2, 3) corners that ``BOXED_FIELDS`` must lie within; what ``tables`` lacks is not checked.
        Empty when the bundle is safe to compute.
        """
        out = []
        for f, table in self.INDEX_FIELDS.items():
            a = getattr(self, f)
            size = tables.get(table)
            if size is None or not len(a):
                continue
            lo, hi = int(a.min()), int(a.max())
            if lo < 0 or hi >= size:
                out.append(f"{f}: values must be in [0, {size}) (the {table} table), got min {lo} max {hi}")
        finite = {}
        for f in self.FINITE_FIELDS:
            a = getattr(self, f)
            finite[f] = bool(np.isfinite(a).all())
            if not finite[f]:
                bad = int(np.count_nonzero(~np.isfinite(a).all(axis=-1) if a.ndim > 1 else ~np.isfinite(a)))
                out.append(f"{f}: values must be finite, {bad} of {len(a)} rows are not")
        box = tables.get("box")
        for f in self.BOXED_FIELDS if box is not None else ():
            a = getattr(self, f)
            if not len(a) or not finite.get(f, bool(np.isfinite(a).all())):
                continue
            lo, hi = a.min(axis=0), a.max(axis=0)
            if (lo < box[0]).any() or (hi > box[1]).any():
                out.append(f"{f}: points must lie in the scene's box {np.round(box, 6).tolist()}, got "
                           f"{np.round([lo, hi], 6).tolist()}")
        for f in self.UNIT_FIELDS:
            a = getattr(self, f)
            if not len(a) or not finite.get(f, bool(np.isfinite(a).all())):
                continue
            # | |v|^2 - 1 | <= 2 tol is | |v| - 1 | <= tol to first order: no square root unless it fails
            sq = np.einsum("ij,ij->i", a, a)
            if np.abs(sq - 1.0).max() > 2 * self.UNIT_TOLERANCE:
                length = np.sqrt(sq)
                off = np.abs(length - 1.0) > self.UNIT_TOLERANCE
                if off.any():
                    out.append(f"{f}: vectors must have unit length, got lengths from {length.min():.6g} "
                               f"to {length.max():.6g} ({int(np.count_nonzero(off))} rows off)")
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "RequestBundle":
        return cls(**{f: np.ascontiguousarray(arrays[f], dtype=cls.DTYPES[f]) for f in cls.FIELDS})

    @classmethod
    def concat(cls, bundles: list["RequestBundle"]) -> "RequestBundle":
        return cls(*(np.concatenate([getattr(b, f) for b in bundles]) for f in cls.FIELDS))

    @classmethod
    def empty(cls) -> "RequestBundle":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int32), np.zeros(0, np.uint64))


def table_sizes(scene) -> dict:
    """What ``RequestBundle.problems`` checks against: the lengths of the scene tables request
    fields index, and the scene's bounding box grown by a margin (requests are surface points)."""
    margin = 1e-3 * scene.extent + 10 * scene.eps
    return {"materials": len(scene.materials.kind), "box": scene.bbox + np.array([[-margin], [margin]])}
