"""Reconstruction filters as Mitsuba 3 defines them (src/rfilters), and their importance sampling.

Mitsuba splats every sample onto the pixels within the filter's radius with weight f(x - centre)
and divides by the summed weights, so a pixel's expected value is the filter-weighted mean of the
radiance around its centre. lightnet gets the same expectation by *filter importance sampling*
(pbrt-v4): each camera sample's offset from the pixel centre is drawn from the filter's own
(normalised) distribution, and every sample weighs 1. That is exact for filters that are never
negative, which all three here are:

- ``box``: 1 on [-0.5, 0.5] (the pixel itself). Sampled as before: the stratified offset is used
  as it is, so a box render is bit-identical to one made before filters existed.
- ``tent``: max(0, 1 - |x| / radius), radius 1 by default.
- ``gaussian``: max(0, exp(-x^2 / (2 stddev^2)) - exp(-radius^2 / (2 stddev^2))), stddev 0.5 by
  default, radius 4 stddev (Mitsuba's default filter when a film names none).

The 2-D filters are separable (f(x) f(y)), so x and y are drawn independently from the 1-D
distribution, by inverting its CDF. The CDF is tabulated on ``NODES`` + 1 evenly spaced nodes
with the pdf linear between nodes: exact for the tent (its kink is a node), within ~1e-5 of the
gaussian. The inversion is monotonic, so the stratification of the samples carries over.

One difference from Mitsuba stays, said in docs/scene-format.md: a sample drawn outside the film
(near its border) still counts for its pixel; Mitsuba renormalises border pixels over the samples
that fall inside the film.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..sampling.jit import jit, jit_inline

NODES = 1024  # even, so x = 0 (the tent's kink) is a node

KIND_BOX, KIND_TABLE = 0, 1


def filter_eval(kind: str, x: np.ndarray, radius: float, stddev: float = 0.5) -> np.ndarray:
    """The 1-D filter ``kind`` at offsets ``x`` (pixels from the pixel centre), unnormalised."""
    x = np.abs(np.asarray(x, dtype=np.float64))
    if kind == "box":
        return (x <= radius).astype(np.float64)
    if kind == "tent":
        return np.maximum(0.0, 1.0 - x / radius)
    if kind == "gaussian":
        alpha = -1.0 / (2.0 * stddev * stddev)
        return np.maximum(0.0, np.exp(alpha * x * x) - math.exp(alpha * radius * radius))
    raise ValueError(f"unknown filter {kind!r}")


@dataclass(frozen=True)
class PixelFilter:
    """A reconstruction filter ready for the camera kernel: ``kind`` (KIND_BOX or KIND_TABLE),
    its radius, and the tabulated values and cumulative integrals at the nodes."""

    name: str
    kind: int
    radius: float
    values: np.ndarray      # filter at the NODES + 1 nodes over [-radius, radius]
    cumulative: np.ndarray  # integral from -radius to each node (piecewise-linear pdf)

    @staticmethod
    def from_desc(desc) -> "PixelFilter":
        """From a scene's ``FilterDesc`` (type, radius, stddev)."""
        if desc is None or desc.type == "box":
            z = np.zeros(2)
            return PixelFilter("box", KIND_BOX, 0.5, z, z)
        r = float(desc.radius)
        xs = np.linspace(-r, r, NODES + 1)
        f = filter_eval(desc.type, xs, r, float(desc.stddev))
        h = 2.0 * r / NODES
        cum = np.concatenate([[0.0], np.cumsum(0.5 * h * (f[1:] + f[:-1]))])
        return PixelFilter(desc.type, KIND_TABLE, r, np.ascontiguousarray(f), np.ascontiguousarray(cum))

    def sample(self, u: np.ndarray) -> np.ndarray:
        """Offsets from the pixel centre for uniform numbers ``u`` in [0, 1) (what the camera kernel
        draws; for the box, u - 0.5)."""
        u = np.ascontiguousarray(u, dtype=np.float64)
        out = np.empty_like(u)
        _sample_many(u, self.kind, self.radius, self.values, self.cumulative, out)
        return out


@jit_inline
def filter_offset(u, kind, radius, values, cumulative):
    """Film offset within the pixel (0..1 is the pixel; beyond for wide filters) for one uniform
    ``u``: u itself for the box (today's arithmetic, bit for bit), else 0.5 + the inverse CDF."""
    if kind == KIND_BOX:
        return u
    n = values.shape[0] - 1
    target = u * cumulative[n]
    lo, hi = 0, n
    while hi - lo > 1:  # the last node with cumulative <= target
        mid = (lo + hi) // 2
        if cumulative[mid] <= target:
            lo = mid
        else:
            hi = mid
    h = 2.0 * radius / n
    f0, f1 = values[lo], values[lo + 1]
    a = target - cumulative[lo]
    k = (f1 - f0) / h
    # Solve f0 t + k t^2 / 2 = a for t in [0, h], in the form that is stable for k -> 0 and f0 -> 0.
    den = f0 + math.sqrt(max(f0 * f0 + 2.0 * k * a, 0.0))
    t = 2.0 * a / den if den > 0.0 else 0.0
    t = min(max(t, 0.0), h)
    return 0.5 + (-radius + lo * h + t)


@jit
def _sample_many(u, kind, radius, values, cumulative, out):
    for i in range(u.shape[0]):
        out[i] = filter_offset(u[i], kind, radius, values, cumulative) - 0.5
