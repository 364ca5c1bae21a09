"""Irradiance records (Ward & Heckbert 1992) as a struct of arrays, the hemisphere estimator that
makes them, and the index that interpolates from them (a linear octree, octree.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...sampling.warp import frame
from .octree import RecordOctree


@dataclass
class Records:
    """A batch of records: one row per record; gradients are (n, channel, xyz)."""

    position: np.ndarray   # (n,3)
    normal: np.ndarray     # (n,3) unit, the side the hemisphere was sampled on
    E: np.ndarray          # (n,3) RGB irradiance
    R: np.ndarray          # (n,) harmonic mean distance, clamped
    grad_r: np.ndarray     # (n,3,3) rotational gradient per channel
    grad_t: np.ndarray     # (n,3,3) translational gradient per channel

    FIELDS = ("position", "normal", "E", "R", "grad_r", "grad_t")

    def __len__(self) -> int:
        return len(self.R)

    @classmethod
    def empty(cls) -> "Records":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                   np.zeros((0, 3, 3)), np.zeros((0, 3, 3)))

    @classmethod
    def concat(cls, parts: list["Records"]) -> "Records":
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in cls.FIELDS))


# --- hemisphere estimator -------------------------------------------------------------------------

def stratified_directions(normal: np.ndarray, u1: np.ndarray, u2: np.ndarray, M: int,
                          N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cosine-distributed directions, one per (theta stratum j, phi stratum k).

    normal: (B,3); u1, u2: (B,M,N) jitters. Returns world directions (B,M,N,3), cos theta and
    sin theta (B,M,N): theta_j = asin(sqrt((j+u1)/M)), phi_k = 2 pi (k+u2)/N (Ward & Heckbert).
    """
    j = np.arange(M)[None, :, None]
    k = np.arange(N)[None, None, :]
    sin2 = (j + u1) / M
    sin_t = np.sqrt(sin2)
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - sin2))
    phi = 2 * np.pi * (k + u2) / N
    t, s = frame(normal)
    d = (t[:, None, None, :] * (sin_t * np.cos(phi))[..., None]
         + s[:, None, None, :] * (sin_t * np.sin(phi))[..., None]
         + normal[:, None, None, :] * cos_t[..., None])
    return d, cos_t, sin_t


def record_estimates(normal: np.ndarray, d: np.ndarray, cos_t: np.ndarray, sin_t: np.ndarray,
                     L: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """E, harmonic mean distance and both gradients from one stratified hemisphere per record.

    normal (B,3); d (B,M,N,3) directions; cos_t, sin_t (B,M,N) of those directions;
    L (B,M,N,3) incident radiance; dist (B,M,N) distance to the first surface (inf on a miss).
    Returns E (B,3), R unclamped (B,), grad_r (B,3,3), grad_t (B,3,3).
    """
    B, M, N = cos_t.shape
    E = np.pi / (M * N) * L.sum(axis=(1, 2))
    inv = np.where(np.isfinite(dist), 1.0 / np.maximum(dist, 1e-300), 0.0)
    s_inv = inv.sum(axis=(1, 2))
    R = np.where(s_inv > 0, (M * N) / np.maximum(s_inv, 1e-300), np.inf)

    # Rotational gradient: d(cos theta)/d(rotation about axis a) = a . (N x d), over the pdf
    # cos/pi; (N x d) / cos = tan(theta) v_k with v_k the tangent at phi + pi/2 (Ward & Heckbert).
    nxd = np.cross(normal[:, None, None, :], d) / np.maximum(cos_t, 1e-6)[..., None]
    grad_r = np.pi / (M * N) * np.einsum("bmnc,bmnx->bcx", L, nxd)

    # Translational gradient (Ward & Heckbert 1992, cosine-weighted strata): each cell wall moves as
    # the origin moves; the projected solid angle it sweeps times the radiance difference across
    # it, the nearer of the two surfaces setting the rate. Walls of constant theta: their formula.
    # Walls of constant phi: the swept projected solid angle is integral cos(theta) dtheta
    # = sin(theta_{j+}) - sin(theta_{j-}) per unit (v . dP) / R; the paper's printed
    # (cos theta_{j-} - cos theta_{j+}) / sin(theta_jk) omits the cosine and overshoots by about
    # 1/cos(theta), which the finite-difference test in tests/ catches (2x on a floor by a wall).
    t_, s_ = frame(normal)
    jj = np.arange(M)
    sin_m = np.sqrt(jj / M)                # sin theta_{j-}
    cos_m = np.sqrt(1.0 - jj / M)          # cos theta_{j-}
    sin_p = np.sqrt((jj + 1) / M)          # sin theta_{j+}
    kk = np.arange(N)
    phi_c = 2 * np.pi * (kk + 0.5) / N     # cell centres: u_k
    phi_m = 2 * np.pi * kk / N             # walls between cells k-1 and k: v_{k-}
    u_k = np.cos(phi_c)[None, :, None] * t_[:, None, :] + np.sin(phi_c)[None, :, None] * s_[:, None, :]
    v_k = -np.sin(phi_m)[None, :, None] * t_[:, None, :] + np.cos(phi_m)[None, :, None] * s_[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        if M > 1:
            rmin = np.minimum(dist[:, 1:, :], dist[:, :-1, :])                       # (B,M-1,N)
            c1 = (2 * np.pi / N) * sin_m[1:] * cos_m[1:] ** 2                        # (M-1,)
            w1 = np.where(np.isfinite(rmin), c1[None, :, None] / rmin, 0.0)
            s1 = np.einsum("bjn,bjnc->bnc", w1, L[:, 1:] - L[:, :-1])
        else:
            s1 = np.zeros((B, N, 3))
        rmin2 = np.minimum(dist, np.roll(dist, 1, axis=2))
        c2 = np.broadcast_to((sin_p - sin_m)[None, :, None], dist.shape)
        w2 = np.where(np.isfinite(rmin2), c2 / rmin2, 0.0)
        s2 = np.einsum("bjn,bjnc->bnc", w2, L - np.roll(L, 1, axis=2))
    grad_t = np.einsum("bnc,bnx->bcx", s1, u_k) + np.einsum("bnc,bnx->bcx", s2, v_k)
    return E, R, grad_r, grad_t


# --- index --------------------------------------------------------------------------------------

class RecordIndex:
    """All records of a cache plus a spatial index over them (a linear octree per threshold).

    ``interpolate`` is Ward's weighted average with both gradient corrections, vectorized over a
    bundle in one jitted pass (octree.py). Thresholds other than ``a`` (the relaxed
    fallback) get their own octree, built on first use; building is a pure function of the
    records, so concurrent first uses build identical tables.
    """

    BEHIND_TOLERANCE = 0.05   # a record in front of P by more than this times a R does not count

    def __init__(self, a: float):
        self.a = float(a)
        self.records = Records.empty()
        self._trees: dict[float, RecordOctree] = {}

    def __len__(self) -> int:
        return len(self.records)

    def insert(self, recs: Records) -> None:
        """Append records; octrees are rebuilt on the next lookup (records arrive in batches)."""
        self.records = Records.concat([self.records, recs])
        self._trees = {}

    def tree(self, a: float) -> RecordOctree:
        t = self._trees.get(a)
        if t is None:
            t = RecordOctree(self.records.position, self.records.R, a)
            self._trees = {**self._trees, a: t}
        return t

    def covered(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """True where at least one record counts (w > 1/a and not behind)."""
        if not len(self.records):
            return np.zeros(len(p), dtype=bool)
        return self.tree(self.a).query(p, n, self.records, self.a, self.BEHIND_TOLERANCE, want_value=False)[1]

    def interpolate(self, p: np.ndarray, n: np.ndarray, a: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Gradient-corrected weighted average E(P) (n,3) and a covered mask (n,)."""
        a = self.a if a is None else float(a)
        if not len(self.records):
            return np.zeros((len(p), 3)), np.zeros(len(p), dtype=bool)
        E, cov, _ = self.tree(a).query(p, n, self.records, a, self.BEHIND_TOLERANCE)
        return E, cov
