"""Small typed readers for user documents that collect problems with their paths instead of raising.

Every reader returns a usable default after recording a problem, so one pass reports every
problem in a file rather than only the first.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..documents import cut, shown

MAX_PROBLEMS = 30      # listed in one error; the rest are counted
MAX_MAGNITUDE = 1e12   # coordinates and radiances beyond this are float32 noise for the tracer


class Problems:
    """Accumulates ``path: message`` strings."""

    def __init__(self) -> None:
        self._items: list[str] = []
        self.count = 0

    def add(self, path: str, msg: str) -> None:
        self.count += 1
        if self.count <= MAX_PROBLEMS:
            self._items.append(f"{path}: {msg}" if path else msg)

    @property
    def items(self) -> list[str]:
        """The first MAX_PROBLEMS problems, then how many more there are."""
        more = self.count - len(self._items)
        return self._items + ([f"... and {more} more problems"] if more else [])

    def __bool__(self) -> bool:
        return self.count > 0


def join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    key = cut(key, 40)  # a user's key may be any length
    return f"{path}.{key}" if path else key


def check_keys(d: dict, allowed: set[str], path: str, probs: Problems, required: set[str] = frozenset()) -> None:
    for k in d:
        if k not in allowed:
            probs.add(join(path, str(k)), f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required):
        if k not in d:
            probs.add(join(path, k), "missing")


def is_number(v: Any) -> bool:
    """An int or float (not a bool) that converts to float64 (ints beyond 1e300 do not)."""
    if isinstance(v, float):
        return True
    return isinstance(v, int) and not isinstance(v, bool) and abs(v) < 1e300


def read_number(d: dict, key: str, path: str, probs: Problems, default: float | None = None,
                minimum: float | None = None, maximum: float | None = None, exclusive_min: bool = False,
                integer: bool = False) -> float | None:
    p = join(path, key)
    if key not in d:
        if default is None:
            probs.add(p, "missing")
        return default
    v = d[key]
    if integer:
        if not isinstance(v, int) or isinstance(v, bool):
            probs.add(p, f"expected an integer, got {type(v).__name__} {shown(v)}")
            return default
    elif not is_number(v):
        probs.add(p, f"expected a number, got {type(v).__name__} {shown(v)}")
        return default
    if isinstance(v, float) and not math.isfinite(v):
        probs.add(p, f"not a finite number ({v})")
        return default
    if minimum is not None and (v <= minimum if exclusive_min else v < minimum):
        probs.add(p, f"must be {'>' if exclusive_min else '>='} {minimum}, got {shown(v)}")
        return default
    if maximum is not None and v > maximum:
        probs.add(p, f"must be <= {maximum}, got {shown(v)}")
        return default
    return v


def read_choice(v: Any, choices: set[str], path: str, probs: Problems) -> str | None:
    """``v`` when it is one of the strings ``choices``, else None (the problem recorded)."""
    if isinstance(v, str) and v in choices:
        return v
    probs.add(path, f"must be one of {sorted(choices)}, got {shown(v)}")
    return None


def read_vector(v: Any, n: int, path: str, probs: Problems, nonnegative: bool = False) -> np.ndarray | None:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        probs.add(path, f"expected a list of {n} numbers, got {shown(v)}")
        return None
    bad = [i for i, x in enumerate(v) if not is_number(x)]
    if bad:
        probs.add(path, f"expected numbers, element {bad[0]} is {shown(v[bad[0]])}")
        return None
    a = np.asarray(v, dtype=np.float64)
    if not _finite_and_bounded(a, path, probs, "contains NaN or infinity",
                               f"magnitude above {MAX_MAGNITUDE:g}, got {shown(list(v))}"):
        return None
    if nonnegative and (a < 0).any():
        probs.add(path, f"must not be negative, got {shown(list(v))}")
        return None
    return a


def _finite_and_bounded(a: np.ndarray, path: str, probs: Problems, not_finite: str, too_large: str) -> bool:
    """Whether every entry of ``a`` is finite and at most MAX_MAGNITUDE; else the problem is added
    (the caller words it: a vector and a matrix say it differently)."""
    if not np.isfinite(a).all():
        probs.add(path, not_finite)
        return False
    if (np.abs(a) > MAX_MAGNITUDE).any():
        probs.add(path, too_large)
        return False
    return True


def read_rgb(v: Any, path: str, probs: Problems) -> np.ndarray | None:
    """A non-negative RGB triple; a single number means grey."""
    if is_number(v):
        v = [v, v, v]
    return read_vector(v, 3, path, probs, nonnegative=True)


def read_matrix(v: Any, path: str, probs: Problems) -> np.ndarray | None:
    """A 4x4 row-major matrix, as a list of 4 rows or 16 numbers; must be affine and invertible."""
    if isinstance(v, dict) and set(v) == {"matrix"}:
        v = v["matrix"]
    if isinstance(v, (list, tuple)) and len(v) == 4 and all(isinstance(r, (list, tuple)) for r in v):
        rows = v
        if any(len(r) != 4 for r in rows):
            probs.add(path, "expected 4 rows of 4 numbers")
            return None
        flat = [x for r in rows for x in r]
    elif isinstance(v, (list, tuple)) and len(v) == 16:
        flat = list(v)
    else:
        probs.add(path, f"expected a 4x4 matrix (4 rows of 4 numbers), got {shown(v)}")
        return None
    if any(not is_number(x) for x in flat):
        probs.add(path, "matrix entries must be numbers")
        return None
    m = np.asarray(flat, dtype=np.float64).reshape(4, 4)
    if not _finite_and_bounded(m, path, probs, "matrix contains NaN or infinity",
                               f"matrix entry of magnitude above {MAX_MAGNITUDE:g}"):
        return None
    if not np.allclose(m[3], [0, 0, 0, 1]):
        probs.add(path, f"last row must be [0, 0, 0, 1] (affine transform), got {shown(m[3].tolist())}")
        return None
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        probs.add(path, "not invertible")
        return None
    return m
