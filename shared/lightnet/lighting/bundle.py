"""The request bundle: many illumination requests as one struct of arrays, in the wire layout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import CodecError
from ..sampling.jit import jit


@dataclass
class RequestBundle:
    """Illumination requests at diffuse surface points.

    Each row asks: what radiance leaves ``position`` toward ``wo`` because of this LightOp's light?
    ``normal`` is the unit surface normal on the side ``wo`` leaves from; ``sample_id`` names the
    camera sample (or photon, or record ray) and keys every random number drawn for the row.

    A field may be None: not carried. An op reads only the fields it declares (``LightOp.READS``),
    and a proxy sends only those (``arrays(fields)``), at the wire precision (``WIRE``). The same
    rounding happens in every process at every node's entry (``for_op``), so a node computes the
    same numbers whether its requests crossed Redis or not.
    """

    position: np.ndarray | None   # (n,3) float64 holding float32 values once at a node
    normal: np.ndarray | None     # (n,3) float64 holding float32 values once at a node
    wo: np.ndarray | None         # (n,3) float64 holding float32 values once at a node
    material: np.ndarray | None   # (n,) int32
    sample_id: np.ndarray | None  # (n,) uint64
    # (n,2) float64 holding float32 values once at a node: texture coordinates at the point, carried
    # only on scenes with textures (scene/textures.py; an op reads it where ``reads_for`` says so).
    uv: np.ndarray | None = None
    # (n,3) float64 holding float32 values once at a node: the interpolated shading normal, on the
    # side of ``normal`` (which stays geometric), carried only on scenes with shading normals
    # (scene/normals.py; an op reads it where ``reads_for`` says so).
    shading_normal: np.ndarray | None = None

    # What an op computes in: exact float64 arithmetic on the values the wire carries.
    DTYPES = {"position": np.float64, "normal": np.float64, "wo": np.float64,
              "material": np.int32, "sample_id": np.uint64, "uv": np.float64, "shading_normal": np.float64}
    # What the wire carries (codec.request_arrays accepts DTYPES too). float32 moves a point by at
    # most 6e-8 of its coordinate, far below scene.eps (1e-5 of the scene's size), and Embree's
    # hits are float32 already; sample ids keep all 64 bits (they key the random streams).
    WIRE = {"position": np.float32, "normal": np.float32, "wo": np.float32,
            "material": np.int32, "sample_id": np.uint64, "uv": np.float32, "shading_normal": np.float32}
    FIELDS = tuple(DTYPES)
    # Fields a bundle may lack though a receiver names them (the whole layout by default): uv exists
    # only on textured scenes, and an op that draws textures checks for it itself.
    OPTIONAL = frozenset({"uv", "shading_normal"})
    # What a bundle from outside the process must satisfy before any kernel sees it. The kernels
    # index scene tables without bounds checks (numba), so an id out of range reads or writes past
    # an array; NaN or non-unit directions give plausible wrong radiance.
    INDEX_FIELDS = {"material": "materials"}      # field -> the table (see ``table_sizes``) it indexes
    FINITE_FIELDS = ("position", "normal", "wo", "uv", "shading_normal")
    UNIT_FIELDS = ("normal", "wo", "shading_normal")  # kernels build frames and cosines from them
    UNIT_TOLERANCE = 1e-3                         # | |v| - 1 | allowed (float32 hit normals pass)
    BOXED_FIELDS = ("position",)                  # surface points: inside the scene's box (``table_sizes``)

    _at_wire = False   # set on bundles made by ``for_op``: their values are wire-rounded already
    _origin = None     # set by ``for_op``: the bundle whose rows these are

    @property
    def origin(self) -> "RequestBundle":
        """The bundle these very rows were first made as (``for_op`` keeps it): what a memo keys on."""
        return self if self._origin is None else self._origin

    @property
    def present(self) -> tuple[str, ...]:
        """The fields this bundle carries."""
        return tuple(f for f in self.FIELDS if getattr(self, f) is not None)

    def __len__(self) -> int:
        for f in self.FIELDS:
            a = getattr(self, f)
            if a is not None:
                return len(a)
        return 0

    def subset(self, index: np.ndarray | slice) -> "RequestBundle":
        out = RequestBundle(*(None if (a := getattr(self, f)) is None else a[index] for f in self.FIELDS))
        out._at_wire = self._at_wire
        return out

    def arrays(self, fields: tuple[str, ...] | frozenset[str] | None = None) -> dict[str, np.ndarray]:
        """The carried arrays by name; with ``fields``, only those (each must be carried), no copies."""
        if fields is None:
            return {f: a for f in self.FIELDS if (a := getattr(self, f)) is not None}
        self.require(fields)
        return {f: a for f in self.FIELDS if f in fields and (a := getattr(self, f)) is not None}

    def require(self, fields, who: str = "this bundle's receiver") -> None:
        """Raise CodecError naming the first of ``fields`` that this bundle does not carry."""
        for f in self.FIELDS:
            if f in fields and getattr(self, f) is None and f not in self.OPTIONAL:
                raise CodecError(f"a.{f}: missing from the request bundle ({who} reads "
                                 f"{', '.join(x for x in self.FIELDS if x in fields)}; it carries "
                                 f"{', '.join(self.present) or 'nothing'})")

    def for_op(self, fields, who: str = "the op") -> "RequestBundle":
        """What a node computes on: only ``fields``, each rounded to its wire precision and held in
        its compute dtype. Idempotent, so a bundle that came over the wire (rounded once already)
        and one made in this process give a node the same numbers: embedded == cluster by
        construction, not by luck."""
        self.require(fields, who)
        if self._at_wire and set(self.present) <= set(fields):
            return self
        keep = (lambda f, a: a) if self._at_wire else wire_round
        out = RequestBundle(*(keep(f, getattr(self, f)) if f in fields else None for f in self.FIELDS))
        out._at_wire, out._origin = True, self.origin
        return out

    def problems(self, tables: dict[str, int]) -> list[str]:
        """What is wrong with this bundle for tables of ``tables`` sizes, one line per field.

        ``tables`` maps a table name (``INDEX_FIELDS`` values) to its length, and ``"box"`` to the
        (2, 3) corners that ``BOXED_FIELDS`` must lie within; what ``tables`` lacks is not checked.
        Empty when the bundle is safe to compute. Fields not carried are not checked (the receiver
        refuses a bundle that lacks a field its op reads: ``require``).
        """
        out = []
        for f, table in self.INDEX_FIELDS.items():
            a = getattr(self, f)
            size = tables.get(table)
            if size is None or a is None or not len(a):
                continue
            lo, hi = int(a.min()), int(a.max())
            if lo < 0 or hi >= size:
                out.append(f"{f}: values must be in [0, {size}) (the {table} table), got min {lo} max {hi}")
        # One pass per (n, 3) field (``_vector_scan``) gives what every check below needs: numpy's
        # isfinite, min/max over axis 0 and einsum took 11 passes, 1.4 ms per 16384-row bundle on
        # every hosted node (docs/performance.md, "Cutting the per-bundle CPU"). The scan only
        # clears a field; one it does not clear goes through the exact numpy checks
        # (``_exact_problems``), so what is refused, and each message, stays as before.
        box = tables.get("box")
        found = ([], [], [])   # finite, box, unit: in that order, as the messages always came
        for f in dict.fromkeys(self.FINITE_FIELDS + self.BOXED_FIELDS + self.UNIT_FIELDS):
            a = getattr(self, f)
            if a is None or not len(a):
                continue
            scan = _vector_scan(a) if a.ndim == 2 and a.shape[1] == 3 and a.dtype.kind == "f" else None
            if scan is not None:
                bad_rows, lo, hi, unit_dev = scan
                ok = bad_rows == 0 or f not in self.FINITE_FIELDS
                if bad_rows == 0 and f in self.BOXED_FIELDS and box is not None:
                    ok = ok and not ((lo < box[0]).any() or (hi > box[1]).any())
                if bad_rows == 0 and f in self.UNIT_FIELDS:
                    # 1e-6 below the bound: a row that rounding (float32 input, the order of the
                    # sum) may put either side of it is decided by the exact check
                    ok = ok and unit_dev <= 2 * self.UNIT_TOLERANCE - 1e-6
                if ok:
                    continue
            for into, msgs in zip(found, self._exact_problems(f, a, box)):
                into += msgs
        return out + found[0] + found[1] + found[2]

    def _exact_problems(self, f: str, a: np.ndarray, box) -> tuple[list[str], list[str], list[str]]:
        """The finite, box and unit checks of field ``f`` (those it is subject to), in numpy: the
        messages of each."""
        fin, boxed, unit = [], [], []
        finite = bool(np.isfinite(a).all())
        if f in self.FINITE_FIELDS and not finite:
            bad = int(np.count_nonzero(~np.isfinite(a).all(axis=-1) if a.ndim > 1 else ~np.isfinite(a)))
            fin.append(f"{f}: values must be finite, {bad} of {len(a)} rows are not")
        if not finite:
            return fin, boxed, unit
        if f in self.BOXED_FIELDS and box is not None:
            lo, hi = a.min(axis=0), a.max(axis=0)
            if (lo < box[0]).any() or (hi > box[1]).any():
                boxed.append(f"{f}: points must lie in the scene's box {np.round(box, 6).tolist()}, got "
                             f"{np.round([lo, hi], 6).tolist()}")
        if f in self.UNIT_FIELDS:
            # | |v|^2 - 1 | <= 2 tol is | |v| - 1 | <= tol to first order: no square root unless it fails
            sq = np.einsum("ij,ij->i", a, a)
            if np.abs(sq - 1.0).max() > 2 * self.UNIT_TOLERANCE:
                length = np.sqrt(sq)
                off = np.abs(length - 1.0) > self.UNIT_TOLERANCE
                if off.any():
                    unit.append(f"{f}: vectors must have unit length, got lengths from {length.min():.6g} "
                                f"to {length.max():.6g} ({int(np.count_nonzero(off))} rows off)")
        return fin, boxed, unit

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], at_wire: bool = False) -> "RequestBundle":
        """A bundle of the named arrays in their compute dtypes; a field not named is not carried.
        ``at_wire``: their values are wire-rounded already (they crossed the wire in ``WIRE``
        dtypes), so ``for_op`` hands them on without rounding them again (two copies a field)."""
        out = cls(**{f: None if arrays.get(f) is None else np.ascontiguousarray(arrays[f], dtype=cls.DTYPES[f])
                     for f in cls.FIELDS})
        out._at_wire = at_wire
        return out

    @classmethod
    def concat(cls, bundles: list["RequestBundle"]) -> "RequestBundle":
        """The rows of ``bundles`` in order; a field carries on only where every bundle carries it."""
        out = cls(*(None if any(getattr(b, f) is None for b in bundles) else
                    np.concatenate([getattr(b, f) for b in bundles]) for f in cls.FIELDS))
        out._at_wire = all(b._at_wire for b in bundles)
        return out

    @classmethod
    def wire_arrays(cls, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``arrays`` as the wire carries them (``WIRE`` dtypes; names outside the layout unchanged)."""
        return {f: _to_wire(a, cls.WIRE[f]) if f in cls.WIRE else a for f, a in arrays.items()}

    @classmethod
    def empty(cls) -> "RequestBundle":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int32), np.zeros(0, np.uint64))


@jit
def _vector_scan(a):
    """One pass over (n, 3) rows: how many hold a non-finite value; over the finite rows the
    least and largest value per column and the largest | |v|^2 - 1 | (summed in float64)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    bad, dev = 0, 0.0
    for i in range(a.shape[0]):
        x, y, z = np.float64(a[i, 0]), np.float64(a[i, 1]), np.float64(a[i, 2])
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            bad += 1
            continue
        lo[0], lo[1], lo[2] = min(lo[0], x), min(lo[1], y), min(lo[2], z)
        hi[0], hi[1], hi[2] = max(hi[0], x), max(hi[1], y), max(hi[2], z)
        dev = max(dev, abs(x * x + y * y + z * z - 1.0))
    return bad, lo, hi, dev


def wire_round(field: str, a: np.ndarray | None) -> np.ndarray | None:
    """``a`` rounded to the wire precision of ``field``, in its compute dtype (exact both ways)."""
    if a is None:
        return None
    wire, compute = RequestBundle.WIRE[field], RequestBundle.DTYPES[field]
    if wire == compute:
        return np.asarray(a, dtype=compute)
    return _to_wire(a, wire).astype(compute)


def _to_wire(a: np.ndarray, dtype) -> np.ndarray:
    """``a`` in ``dtype``; a finite float past float32's range becomes its largest value, not inf,
    so the receiver's checks say what is wrong with it (out of the scene's box, not "not finite")."""
    a = np.asarray(a)
    if dtype != np.float32 or a.dtype == np.float32:
        return np.asarray(a, dtype=dtype)
    with np.errstate(over="ignore"):
        out = a.astype(np.float32)
    if not np.isfinite(out).all():
        big = np.isinf(out) & np.isfinite(a)
        out[big] = np.copysign(np.finfo(np.float32).max, a[big])
    return out


def wire_result(radiance: np.ndarray, precision=np.float32) -> np.ndarray:
    """A node's radiance as it leaves the node: rounded to ``precision`` (the op's RESULT), held
    in float64. Every node's result is rounded so in every process, so a combine sums the same
    numbers whether its inputs answered over Redis or in-process."""
    if precision == np.float64:
        return np.asarray(radiance, dtype=np.float64)
    return np.asarray(radiance, dtype=precision).astype(np.float64)


def reply_radiance(radiance: np.ndarray) -> np.ndarray:
    """A result as a reply carries it: float32 where that is exact (every op's result but a
    combine's, rounded at its node's boundary), else float64, so the wire never rounds."""
    r32 = radiance.astype(np.float32)
    return r32 if np.array_equal(r32, radiance) else np.asarray(radiance, dtype=np.float64)


def table_sizes(scene) -> dict:
    """What ``RequestBundle.problems`` checks against: the lengths of the scene tables request
    fields index, and the scene's bounding box grown by a margin (requests are surface points)."""
    margin = 1e-3 * scene.extent + 10 * scene.eps
    return {"materials": len(scene.materials.kind), "box": scene.bbox + np.array([[-margin], [margin]])}
