"""A linear octree over irradiance records, and the jitted lookup that interpolates from it.

Like Radiance's ambient octree, a record lives at the depth whose node size s matches its
validity radius r = a * R (r <= s < 2r), in every node of that depth its ball touches (at most
3 per axis). Nodes are integer keys in a sorted table with one open-addressing hash table over
(depth, key), so a lookup is: per occupied depth, one hash probe for the point's node, then the
records listed there. Measured on the Cornell box: the cKDTree joins this replaces took 70 % of
the op's render time; one fused pass per bundle (numba, GIL released) replaces them.
"""

from __future__ import annotations

import math

import numpy as np

from ...sampling.jit import jit, jit_inline

_BITS = 21
_SPAN = 1 << _BITS


class RecordOctree:
    """Node tables for one set of records and one threshold ``a`` (radius a * R)."""

    def __init__(self, position: np.ndarray, R: np.ndarray, a: float):
        self.a = float(a)
        n = len(R)
        radius = a * R
        lo, hi = position.min(axis=0), position.max(axis=0)
        pad = float(radius.max())
        self.origin = lo - 2 * pad
        size = float((hi - lo).max() + 4 * pad)
        depth = np.clip(np.floor(np.log2(size / radius)).astype(np.int64), 0, _BITS - 1)
        self.root = size
        depths = np.unique(depth)
        self.depths = depths.astype(np.int64)
        self.node_size = size / np.exp2(depths)
        self.inv_size = 1.0 / self.node_size
        offs = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
        key_parts, rec_parts = [], []
        self.key_start = np.zeros(len(depths) + 1, dtype=np.int64)
        for li, d in enumerate(depths):  # loops over octree depths, never over records
            idx = np.nonzero(depth == d)[0]
            s = size / 2.0 ** d
            # Scaled by the inverse as the lookup does, so both place a point in the same node.
            rel = (position[idx] - self.origin) * (1.0 / s)
            cell = np.floor(rel).astype(np.int64)
            cand = cell[:, None, :] + offs[None, :, :]                       # (m,27,3)
            # Keep the nodes the ball really touches: distance from centre to the node box <= r.
            nearest = np.clip(rel[:, None, :], cand, cand + 1)
            dist = np.linalg.norm((nearest - rel[:, None, :]) * s, axis=2)
            ok = (dist <= radius[idx][:, None]) & (cand >= 0).all(axis=2) & (cand < _SPAN).all(axis=2)
            ri = np.broadcast_to(idx[:, None], ok.shape)[ok]
            c = cand[ok]
            key = (c[:, 0] * _SPAN + c[:, 1]) * _SPAN + c[:, 2]
            order = np.lexsort((ri, key))
            key_parts.append(key[order])
            rec_parts.append(ri[order])
        recs = np.concatenate(rec_parts) if rec_parts else np.zeros(0, np.int64)
        # Compress to unique keys per depth with CSR ranges into ``recs``.
        uk, starts, ks = [], [], [0]
        base = 0
        for part in key_parts:
            u, first = np.unique(part, return_index=True)
            uk.append(u)
            starts.append(first + base)
            base += len(part)
            ks.append(ks[-1] + len(u))
        self.keys = np.concatenate(uk) if uk else np.zeros(0, np.int64)
        self.cell_start = np.concatenate(starts + [np.array([len(recs)])]).astype(np.int64)
        self.key_start = np.array(ks, dtype=np.int64)
        self.cell_rec = recs.astype(np.int64)
        self.n = n
        # One open-addressing hash table over (depth, key) -> node row: a lookup is ~1 probe per
        # depth instead of a binary search (which was most of the lookup's time).
        bits = max(4, int(np.ceil(np.log2(max(2 * len(self.keys), 1)))))
        self.hash_shift = np.uint64(64 - bits)
        self.hash_slot = np.full(1 << bits, -1, dtype=np.int64)
        level = np.repeat(np.arange(len(depths), dtype=np.int64), np.diff(self.key_start))
        _fill_hash(self.keys, level, self.hash_slot, self.hash_shift)
        self.key_level = level

    def query(self, p: np.ndarray, n: np.ndarray, rec, a: float, behind: float,
              want_value: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E (m,3), covered (m,), records counted per point (m,)) by Ward's weighted average of the
        records ``rec`` (a Records); with ``want_value`` False it stops at the first counting record."""
        m = len(p)
        out = np.zeros((m, 3))
        cov = np.zeros(m, dtype=np.bool_)
        cnt = np.zeros(m, dtype=np.int64)
        if m and self.n:
            _interpolate(np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(n, dtype=np.float64),
                         float(a), float(behind), self.origin, self.inv_size,
                         self.hash_slot, self.hash_shift, self.keys, self.key_level, self.cell_start, self.cell_rec,
                         rec.position, rec.normal, rec.E, rec.R, rec.grad_r, rec.grad_t, want_value,
                         out, cov, cnt)
        return out, cov, cnt


_GOLD = np.uint64(0x9E3779B97F4A7C15)


@jit_inline
def _slot(key, level, shift):
    h = (np.uint64(key) ^ (np.uint64(level) << np.uint64(58))) * _GOLD
    return np.int64(h >> shift)


@jit
def _fill_hash(keys, level, slot, shift):
    mask = slot.shape[0] - 1
    for j in range(keys.shape[0]):
        h = _slot(keys[j], level[j], shift)
        while slot[h] >= 0:
            h = (h + 1) & mask
        slot[h] = j


@jit_inline
def _find(key, level, slot, shift, keys, key_level):
    """Row of node ``key`` at depth index ``level``, or -1."""
    mask = slot.shape[0] - 1
    h = _slot(key, level, shift)
    while True:
        j = slot[h]
        if j < 0:
            return -1
        if keys[j] == key and key_level[j] == level:
            return j
        h = (h + 1) & mask


@jit
def _interpolate(p, n, a, behind, origin, inv_size, slot, shift, keys, key_level, cell_start, cell_rec,
                 rp, rn, rE, rR, rgr, rgt, want_value, out, cov, cnt):
    span = np.int64(_SPAN)
    for i in range(p.shape[0]):
        px, py, pz = p[i, 0], p[i, 1], p[i, 2]
        nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        wsum = 0.0
        c = 0
        for li in range(inv_size.shape[0]):
            s = inv_size[li]
            ix = math.floor((px - origin[0]) * s)
            iy = math.floor((py - origin[1]) * s)
            iz = math.floor((pz - origin[2]) * s)
            if ix < 0 or iy < 0 or iz < 0 or ix >= span or iy >= span or iz >= span:
                continue
            key = (np.int64(ix) * span + np.int64(iy)) * span + np.int64(iz)
            j = _find(key, li, slot, shift, keys, key_level)
            if j < 0:
                continue
            for q in range(cell_start[j], cell_start[j + 1]):
                r = cell_rec[q]
                dx, dy, dz = px - rp[r, 0], py - rp[r, 1], pz - rp[r, 2]
                dn = nx * rn[r, 0] + ny * rn[r, 1] + nz * rn[r, 2]
                e = math.sqrt(dx * dx + dy * dy + dz * dz) / rR[r] + math.sqrt(max(0.0, 1.0 - dn))
                if e >= a:  # w = 1/e must exceed 1/a
                    continue
                # Not behind: a record in front of P (P under its surface) does not count.
                d = 0.5 * (dx * (nx + rn[r, 0]) + dy * (ny + rn[r, 1]) + dz * (nz + rn[r, 2]))
                if d < -behind * a * rR[r]:
                    continue
                c += 1
                if not want_value:
                    break
                # A point exactly at a record takes it with a huge finite weight (e clamped).
                w = 1.0 / max(e, 1e-12)
                cx = rn[r, 1] * nz - rn[r, 2] * ny
                cy = rn[r, 2] * nx - rn[r, 0] * nz
                cz = rn[r, 0] * ny - rn[r, 1] * nx
                v0 = rE[r, 0] + rgr[r, 0, 0] * cx + rgr[r, 0, 1] * cy + rgr[r, 0, 2] * cz \
                    + rgt[r, 0, 0] * dx + rgt[r, 0, 1] * dy + rgt[r, 0, 2] * dz
                v1 = rE[r, 1] + rgr[r, 1, 0] * cx + rgr[r, 1, 1] * cy + rgr[r, 1, 2] * cz \
                    + rgt[r, 1, 0] * dx + rgt[r, 1, 1] * dy + rgt[r, 1, 2] * dz
                v2 = rE[r, 2] + rgr[r, 2, 0] * cx + rgr[r, 2, 1] * cy + rgr[r, 2, 2] * cz \
                    + rgt[r, 2, 0] * dx + rgt[r, 2, 1] * dy + rgt[r, 2, 2] * dz
                s0 += w * v0
                s1 += w * v1
                s2 += w * v2
                wsum += w
            if c and not want_value:
                break
        cnt[i] = c
        if c:
            cov[i] = True
            if want_value:
                # Extrapolated gradients can overshoot below zero; irradiance cannot be negative.
                out[i, 0] = max(0.0, s0 / wsum)
                out[i, 1] = max(0.0, s1 / wsum)
                out[i, 2] = max(0.0, s2 / wsum)
