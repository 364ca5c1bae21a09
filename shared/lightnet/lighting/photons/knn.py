"""A kd-tree over photons and the k-nearest density estimate as jitted kernels.

The estimate asks for the k nearest photons at every camera hit (photon-gi.yaml: k = 200). scipy's
cKDTree answered the query, and numpy then gathered the (rows, k) neighbours' directions and
powers and weighted them; that took about 115 us a lookup at k = 200 (measured on the caustics
example), most of a photon-gi render. Here one pass per request walks the tree with a bounded
max-heap of the k best and sums the filtered power directly (GIL released, so tile threads run in
parallel).

Tree: photons are permuted into tree order; node i covers rows [lo_i, hi_i), split at the median of
its widest axis (children 2i+1, 2i+2), leaves hold at most LEAF photons. Building is a pure
function of the input order (deterministic).
"""

from __future__ import annotations

import math

import numpy as np

from ...sampling.jit import jit, jit_inline

LEAF = 8
BOX, CONE, EPANECHNIKOV = 0, 1, 2
_STACK = 128


def tree_size(n: int) -> int:
    """Nodes of the complete binary tree deep enough that no leaf holds more than LEAF of n points."""
    nodes = 1
    while (n + nodes - 1) // nodes > LEAF:
        nodes *= 2
    return 2 * nodes - 1


class PhotonTree:
    """Points in tree order (positions float64, a float32 payload per point: a photon's direction
    and power, a precomputation site's normal) and the node table."""

    def __init__(self, position: np.ndarray, dir_pow: np.ndarray, size: int | None = None):
        """``size``: the node count of the complete tree, by default the one deep enough for
        LEAF; a shard's cell (shards.py) passes the size of its subtree of the whole map's tree."""
        n = len(position)
        pos = np.ascontiguousarray(position, dtype=np.float64)
        self.size = tree_size(n) if size is None else int(size)
        self.lo = np.zeros(self.size, dtype=np.int64)
        self.hi = np.zeros(self.size, dtype=np.int64)
        self.dim = np.full(self.size, -1, dtype=np.int64)
        self.split = np.zeros(self.size)
        perm = np.arange(n, dtype=np.int64)
        _build(pos, perm, self.lo, self.hi, self.dim, self.split, self.size, self.size)
        self.perm = perm
        self.position = np.ascontiguousarray(pos[perm])
        self.dir_pow = np.ascontiguousarray(np.asarray(dir_pow, dtype=np.float32)[perm])

    @classmethod
    def in_place(cls, position: np.ndarray, dir_pow: np.ndarray, size: int | None = None) -> "PhotonTree":
        """The tree ``PhotonTree(position, dir_pow, size)`` builds, every array identical, built over
        arrays handed over to it (C-contiguous float64 (n, 3) and float32 (n, w)): they are reordered
        into tree order in place, not copied, so a caller that has just gathered them (a shard,
        shards.py) does not hold them twice. The caller must not use them otherwise afterwards."""
        if not (position.dtype == np.float64 and dir_pow.dtype == np.float32 and position.flags.c_contiguous
                and dir_pow.flags.c_contiguous and len(position) == len(dir_pow)):
            raise ValueError("PhotonTree.in_place: C-contiguous float64 points and float32 payload, row for row")
        t = cls.__new__(cls)
        n = len(position)
        t.size = tree_size(n) if size is None else int(size)
        t.lo, t.hi = np.zeros(t.size, dtype=np.int64), np.zeros(t.size, dtype=np.int64)
        t.dim, t.split = np.full(t.size, -1, dtype=np.int64), np.zeros(t.size)
        t.perm = np.arange(n, dtype=np.int64)
        _build(position, t.perm, t.lo, t.hi, t.dim, t.split, t.size, t.size)
        done = np.zeros(n, dtype=np.bool_)
        _permute_rows(position, t.perm, done)
        done[:] = False
        _permute_rows(dir_pow, t.perm, done)
        t.position, t.dir_pow = position, dir_pow
        return t

    TABLES = ("perm", "lo", "hi", "dim", "split")   # what a build makes besides the reordered points

    def tables(self) -> dict[str, np.ndarray]:
        """The permutation and node table: with the points in input order, all a copy needs
        (``from_tables``), so a cluster builds a tree once and ships these instead of the points."""
        return {k: getattr(self, k) for k in self.TABLES}

    @classmethod
    def from_tables(cls, position: np.ndarray, dir_pow: np.ndarray, tables: dict[str, np.ndarray]) -> "PhotonTree":
        """The tree ``PhotonTree(position, dir_pow)`` builds, from its ``tables()``, without
        building: the points are reordered by the same permutation, so every array is identical."""
        t = cls.__new__(cls)
        t.perm = np.ascontiguousarray(tables["perm"], dtype=np.int64)
        t.lo, t.hi, t.dim = (np.ascontiguousarray(tables[k], dtype=np.int64) for k in ("lo", "hi", "dim"))
        t.split = np.ascontiguousarray(tables["split"], dtype=np.float64)
        t.size = len(t.lo)
        n = len(position)
        if len(t.perm) != n or not (len(t.hi) == len(t.dim) == len(t.split) == t.size) or (
                n and (t.perm.min() < 0 or t.perm.max() >= n)):
            raise ValueError(f"kd-tree tables do not fit {n} points")
        t.position = np.ascontiguousarray(np.ascontiguousarray(position, dtype=np.float64)[t.perm])
        t.dir_pow = np.ascontiguousarray(np.asarray(dir_pow, dtype=np.float32)[t.perm])
        return t

    def nbytes(self) -> int:
        return (self.position.nbytes + self.dir_pow.nbytes + self.perm.nbytes + self.lo.nbytes
                + self.hi.nbytes + self.dim.nbytes + self.split.nbytes)

    def flux_density(self, p: np.ndarray, n: np.ndarray, k: int, max_radius: float, filt: int,
                     cone_k: float) -> tuple[np.ndarray, np.ndarray]:
        """(flux density (m,3), photons found within the radius (m,)): PhotonMap.flux_density's
        estimate (its docstring has the rules)."""
        m = len(p)
        out = np.zeros((m, 3))
        found = np.zeros(m, dtype=np.int64)
        if m and len(self.position):
            _estimate(self.position, self.dir_pow, self.lo, self.hi, self.dim, self.split,
                      np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(n, dtype=np.float64),
                      int(min(k, len(self.position))), float(max_radius), int(filt), float(cone_k), out, found)
        return out, found

    def nearest_agreeing(self, p: np.ndarray, n: np.ndarray, value: np.ndarray, candidates: int,
                         max_radius: float, min_dot: float) -> tuple[np.ndarray, np.ndarray]:
        """For points whose payload is a unit normal: ``value`` (tree order, (size, 3)) of the nearest
        of the ``candidates`` nearest points within ``max_radius`` whose normal has dot > ``min_dot``
        with the request's; (values (m,3), found (m,) bool), zeros where none agrees."""
        m = len(p)
        out = np.zeros((m, 3))
        ok = np.zeros(m, dtype=np.bool_)
        if m and len(self.position):
            _nearest_agreeing(self.position, self.dir_pow, np.ascontiguousarray(value, dtype=np.float64), self.lo,
                              self.hi, self.dim, self.split, np.ascontiguousarray(p, dtype=np.float64),
                              np.ascontiguousarray(n, dtype=np.float64), int(min(candidates, len(self.position))),
                              float(max_radius), float(min_dot), out, ok)
        return out, ok

    def kth_distance(self, p: np.ndarray, k: int, skip_zero: bool) -> tuple[np.ndarray, np.ndarray]:
        """Unbounded: distances (m, k) to the k nearest photons, sorted (inf where fewer exist);
        ``skip_zero`` drops one photon at distance 0 (the probe's own)."""
        m = len(p)
        kk = int(k + (1 if skip_zero else 0))
        d = np.full((m, kk), np.inf)
        if m and len(self.position):
            _knn_dist(self.position, self.lo, self.hi, self.dim, self.split,
                      np.ascontiguousarray(p, dtype=np.float64), min(kk, len(self.position)), d)
        return (d[:, 1:] if skip_zero else d), d


@jit
def _build(pos, perm, lo, hi, dim, split, size, stop):
    """Split nodes [0, stop) of the complete tree of ``size`` nodes (stop = size: the whole tree;
    shards.py stops after the top levels, whose tables then need only 2 * stop + 1 entries)."""
    n = perm.shape[0]
    lo[0], hi[0] = 0, n
    for node in range(stop):
        a, b = lo[node], hi[node]
        left = 2 * node + 1
        if left >= size:
            continue                       # a leaf of the complete tree
        if b - a <= LEAF:
            # Too few photons to split: the node stays a leaf (dim -1), its children empty.
            lo[left], hi[left] = b, b
            lo[left + 1], hi[left + 1] = b, b
            continue
        best, ax = -1.0, 0
        for d in range(3):
            mn, mx = np.inf, -np.inf
            for i in range(a, b):
                v = pos[perm[i], d]
                mn = min(mn, v)
                mx = max(mx, v)
            if mx - mn > best:
                best, ax = mx - mn, d
        mid = (a + b) // 2
        _select(pos, perm, a, b, mid, ax)
        dim[node] = ax
        split[node] = pos[perm[mid], ax]
        lo[left], hi[left] = a, mid
        lo[left + 1], hi[left + 1] = mid, b


@jit
def _permute_rows(a, perm, done):
    """a[i] = a[perm[i]] as it was, for every row, in place: cycle by cycle (``done``: n False)."""
    w = a.shape[1]
    tmp = np.empty(w, dtype=a.dtype)
    for start in range(perm.shape[0]):
        if done[start]:
            continue
        for c in range(w):
            tmp[c] = a[start, c]
        i = start
        while True:
            j = perm[i]
            done[i] = True
            if j == start:
                for c in range(w):
                    a[i, c] = tmp[c]
                break
            for c in range(w):
                a[i, c] = a[j, c]
            i = j


@jit
def _select(pos, perm, a, b, kth, ax):
    """Reorder perm[a:b] so that perm[kth] holds the element of rank kth - a by coordinate ax,
    smaller-or-equal ones before it, larger-or-equal after (Hoare's quickselect, median of 3)."""
    lo, hi = a, b - 1
    while hi > lo:
        m = (lo + hi) // 2
        x0, x1, x2 = pos[perm[lo], ax], pos[perm[m], ax], pos[perm[hi], ax]
        pivot = max(min(x0, x1), min(max(x0, x1), x2))
        i, j = lo, hi
        while i <= j:
            while pos[perm[i], ax] < pivot:
                i += 1
            while pos[perm[j], ax] > pivot:
                j -= 1
            if i <= j:
                t = perm[i]
                perm[i] = perm[j]
                perm[j] = t
                i += 1
                j -= 1
        if kth <= j:
            hi = j
        elif kth >= i:
            lo = i
        else:
            return


@jit_inline
def _heap_push(hd, hi_, count, k, d2, idx):
    """Max-heap of the k smallest d2 seen (hd: distances, hi_: indices); returns the new count."""
    if count < k:
        # Append, then sift the new element up.
        c = count
        count += 1
        while c > 0 and hd[(c - 1) // 2] < d2:
            parent = (c - 1) // 2
            hd[c] = hd[parent]
            hi_[c] = hi_[parent]
            c = parent
    elif d2 < hd[0]:
        # Replace the root, then sift it down.
        c = 0
        while 2 * c + 1 < k:
            big = 2 * c + 1
            if big + 1 < k and hd[big + 1] > hd[big]:
                big += 1
            if hd[big] <= d2:
                break
            hd[c] = hd[big]
            hi_[c] = hi_[big]
            c = big
    else:
        return count
    hd[c] = d2
    hi_[c] = idx
    return count


@jit_inline
def _scratch(k):
    """A query's heap (distances, indices) and traversal stack (nodes, squared distances)."""
    return (np.empty(k), np.empty(k, dtype=np.int64), np.empty(_STACK, dtype=np.int64), np.empty(_STACK))


@jit_inline
def _carry_push(hd, hslot, count, k, d2, tree_index, payload_row, index, payload):
    """_heap_push of one photon for a search that travels (shards.py): the heap holds slots, and
    the photon's index and payload are stored in the slot it takes (a new one while the heap
    fills, the evicted root's after), so the heap means the same wherever it is continued."""
    if count < k:
        s = count
    elif d2 < hd[0]:
        s = hslot[0]
    else:
        return count
    count = _heap_push(hd, hslot, count, k, d2, s)
    index[s] = tree_index
    for c in range(6):
        payload[s, c] = payload_row[c]
    return count


# Inlined, like the project's other per-ray helpers: a call passing arrays costs ~90 ns, and a
# k = 100 query pushes a few hundred candidates.
@jit_inline
def _search(pos, lo, hi, dim, split, x, y, z, k, r2, hd, hidx, st_node, st_d2):
    """The k nearest photons to (x, y, z) within sqrt(r2): fills the heap, returns the count."""
    return _descend(pos, lo, hi, dim, split, x, y, z, k, r2, hd, hidx, 0, st_node, st_d2, 0, pos, hidx, pos, False)


@jit_inline
def _descend(pos, lo, hi, dim, split, x, y, z, k, r2, hd, hidx, count, st_node, st_d2, base, dir_pow, index,
             payload, carry):
    """The search from the root of this tree with a heap of ``count`` already: plain (``carry``
    False: ``hidx`` gets tree rows) or carried between shards (shards.py: ``hidx`` gets slots, and
    ``index``/``payload`` the photon's ``base`` + row and its ``dir_pow`` row, _carry_push); the
    same pushes and bounds either way. Returns the count. ``carry`` is a constant at every call,
    so the branch compiles away."""
    st_node[0] = 0
    st_d2[0] = 0.0
    top = 1
    while top > 0:
        top -= 1
        node = st_node[top]
        bound = hd[0] if count == k else r2
        if st_d2[top] > bound:
            continue
        while True:
            ax = dim[node]
            if ax < 0:
                bound = hd[0] if count == k else r2
                for i in range(lo[node], hi[node]):
                    dx = pos[i, 0] - x
                    dy = pos[i, 1] - y
                    dz = pos[i, 2] - z
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 <= bound:
                        if carry:
                            count = _carry_push(hd, hidx, count, k, d2, base + i, dir_pow[i], index, payload)
                        else:
                            count = _heap_push(hd, hidx, count, k, d2, i)
                        if count == k:
                            bound = hd[0]
                break
            q = x if ax == 0 else (y if ax == 1 else z)
            diff = q - split[node]
            near = 2 * node + 1 if diff < 0 else 2 * node + 2
            far = 2 * node + 2 if diff < 0 else 2 * node + 1
            bound = hd[0] if count == k else r2
            # The stack holds at most one far child per level of the tree (depth < 64).
            if diff * diff <= bound:
                st_node[top] = far
                st_d2[top] = diff * diff
                top += 1
            node = near
    return count


@jit
def _estimate(pos, dir_pow, lo, hi, dim, split, p, n, k, max_radius, filt, cone_k, out, found):
    hd, hidx, st_node, st_d2 = _scratch(k)
    r2max = max_radius * max_radius
    norm_cone = 1.0 / (1.0 - 2.0 / (3.0 * cone_k))
    for row in range(p.shape[0]):
        x, y, z = p[row, 0], p[row, 1], p[row, 2]
        c = _search(pos, lo, hi, dim, split, x, y, z, k, r2max, hd, hidx, st_node, st_d2)
        found[row] = c
        if c:
            _density(hd, hidx, c, k, dir_pow, n[row, 0], n[row, 1], n[row, 2], max_radius, filt, cone_k,
                     norm_cone, out[row])


@jit_inline
def _density(hd, slot, c, k, dir_pow, nx, ny, nz, max_radius, filt, cone_k, norm_cone, out):
    """One query's estimate from its final heap of ``c`` (>= 1) photons, summed in heap order:
    ``hd`` the squared distances, ``slot[j]`` the row of ``dir_pow`` (direction, power) of heap
    entry j; written to ``out`` (3,). Also the sharded map's (shards.py), so its bits are these."""
    # r: the k-th distance when k were found, else the fixed radius (Jensen).
    r = math.sqrt(hd[0]) if c == k else max_radius
    r = max(r, 1e-9 * max_radius)
    s0 = s1 = s2 = 0.0
    for j in range(c):
        i = slot[j]
        # Only photons arriving on the side the normal faces (float32 products, as before).
        facing = (np.float32(dir_pow[i, 0]) * np.float32(nx) + np.float32(dir_pow[i, 1]) * np.float32(ny)
                  + np.float32(dir_pow[i, 2]) * np.float32(nz))
        if facing >= 0:
            continue
        if filt == BOX:
            w = 1.0
        elif filt == CONE:
            w = (1.0 - math.sqrt(hd[j]) / (cone_k * r)) * norm_cone
        else:
            t = math.sqrt(hd[j]) / r
            w = 2.0 * (1.0 - t * t)
        s0 += w * dir_pow[i, 3]
        s1 += w * dir_pow[i, 4]
        s2 += w * dir_pow[i, 5]
    area = math.pi * r * r
    out[0] = s0 / area
    out[1] = s1 / area
    out[2] = s2 / area


@jit
def _knn_dist(pos, lo, hi, dim, split, p, k, d):
    hd, hidx, st_node, st_d2 = _scratch(k)
    for row in range(p.shape[0]):
        c = _search(pos, lo, hi, dim, split, p[row, 0], p[row, 1], p[row, 2], k, np.inf, hd, hidx,
                    st_node, st_d2)
        srt = np.sort(hd[:c])
        for j in range(c):
            d[row, j] = math.sqrt(srt[j])


@jit
def _nearest_agreeing(pos, normal, value, lo, hi, dim, split, p, n, k, max_radius, min_dot, out, ok):
    hd, hidx, st_node, st_d2 = _scratch(k)
    r2 = max_radius * max_radius
    for row in range(p.shape[0]):
        c = _search(pos, lo, hi, dim, split, p[row, 0], p[row, 1], p[row, 2], k, r2, hd, hidx, st_node, st_d2)
        best, best_d = -1, np.inf
        for j in range(c):
            i = hidx[j]
            # float32 products, as the numpy reference in tests/test_photon_knn.py computes them
            dot = (np.float32(normal[i, 0]) * np.float32(n[row, 0]) + np.float32(normal[i, 1]) * np.float32(n[row, 1])
                   + np.float32(normal[i, 2]) * np.float32(n[row, 2]))
            # Nearest first; among equal distances the lower tree index, so the answer is unique.
            if dot > min_dot and (hd[j] < best_d or (hd[j] == best_d and i < best)):
                best, best_d = i, hd[j]
        if best >= 0:
            ok[row] = True
            out[row, 0] = value[best, 0]
            out[row, 1] = value[best, 1]
            out[row, 2] = value[best, 2]
