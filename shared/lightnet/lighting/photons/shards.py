"""Sharded photon maps: the top levels of the map's balanced kd-tree cut it into cells, each shard
holds the subtrees of its cells only, and a lookup is the unsharded tree's search carried from
shard to shard, so every answer is the unsharded map's bit for bit.

Why carry the search instead of asking every shard for its k nearest and merging: the estimate
sums the k neighbours' power in the order of the search's max-heap (knn._estimate), and that order
depends on the order the tree's leaves were visited in, evicted photons included. A merge of
per-shard lists gives the same set (distance, then tree index) but not the same sum, so not the
same bits. The search of the whole tree is a depth-first walk: once it enters a cell's subtree it
finishes it before it pops anything pushed above, so the walk of the top levels (a few nodes, held
by the caller: ``ShardPlan``) decides which cell comes next and whether a cell can be skipped (its
splitting plane is farther than the current k-th distance or the radius), and the shard owning
that cell continues the search with the heap as it stands (``PhotonShard.continue_search``). A
query near no cell edge visits one shard; the rounds are as many as the most shards any query
meets, and in each round every shard answers its queries at once.

The heap travels as (squared distances, slots, count) plus, per slot, the photon's global tree
index and its payload (direction and power): the caller needs the payload of the final k to
compute the estimate (``_finish_estimate``, the arithmetic of knn._estimate) and the index for
exact tie rules; the shards never see each other's photons.

The split (``split_plan``) is the whole tree's build stopped after the top levels (knn._build with
``stop``), on float32 positions and a 32-bit permutation (16 bytes a photon, transient): the cells'
photons in the order the whole build leaves them, so a cell's subtree built on its shard with the
whole tree's depth (``PhotonTree(size=...)``) is the whole tree's subtree, node for node. One shard
(``shards: 1``) is one cell: the plain tree. Everything here is numpy and numba and knows no
Redis: a shard held elsewhere is any object with ``begin`` (``Shard``; on a cluster
distribution/shard_router.py's ``RemoteShard``). docs/photonmap.md, "Sharded photon maps".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Protocol, Sequence

import numpy as np

from ...sampling.jit import jit
from .kdtree_estimate import FILTER_CODES
from .knn import LEAF, PhotonTree, _build, _density, _descend, tree_size

MAX_LEVELS = 12          # at most 4096 cells
CELL_SLACK = 1.15        # a shard holds at most 1.15 / shards of the cells (the memory target)


def top_levels(n: int, shards: int) -> int:
    """Levels of the whole tree that cut ``n`` photons into cells for ``shards`` shards: the fewest
    whose 2^L cells share out over the shards within CELL_SLACK of 1/shards each (2 shards: one
    level; 3: three levels, 8 cells as 3, 3, 2; 5: five levels), and no deeper than the tree's internal nodes (a
    small map gets fewer cells, some shards then hold none)."""
    if shards < 1:
        raise ValueError(f"shards must be >= 1, got {shards}")
    depth = (tree_size(n) + 1).bit_length() - 2          # log2 of the leaf count
    cap = min(MAX_LEVELS, max(depth - 1, 0))
    for levels in range(cap + 1):
        cells = 1 << levels
        if cells >= shards and -(-cells // shards) * shards <= CELL_SLACK * cells:
            return levels
    return cap


@dataclass
class ShardPlan:
    """The top levels of the whole tree: what the caller walks, and which shard owns each cell.

    ``dim``/``split``: the 2^L - 1 top nodes; ``cell_lo``/``cell_hi``: each cell's range of the
    whole tree order; ``owner``: cell -> shard (contiguous runs, so a shard's photons are one range
    of the tree order); ``size``: the whole tree's node count; ``n``: photons in the map."""

    levels: int
    shards: int
    n: int
    size: int
    dim: np.ndarray
    split: np.ndarray
    cell_lo: np.ndarray
    cell_hi: np.ndarray
    owner: np.ndarray

    @property
    def cells(self) -> int:
        return 1 << self.levels

    @property
    def cell_size(self) -> int:
        """Node count of a cell's subtree of the whole tree."""
        return ((self.size + 1) >> self.levels) - 1

    def cells_of(self, shard: int) -> np.ndarray:
        return np.nonzero(self.owner == shard)[0]

    def photon_range(self, shard: int) -> tuple[int, int]:
        """[a, b) of the whole tree order held by ``shard`` (empty when it owns no cell)."""
        c = self.cells_of(shard)
        return (int(self.cell_lo[c[0]]), int(self.cell_hi[c[-1]])) if len(c) else (0, 0)

    def tables(self) -> dict[str, np.ndarray]:
        """What a shard or a caller needs besides its photons (a few kB), as arrays."""
        head = np.array([self.levels, self.shards, self.n, self.size], dtype=np.int64)
        return {"head": head, "dim": self.dim, "split": self.split, "cell_lo": self.cell_lo,
                "cell_hi": self.cell_hi, "owner": self.owner}

    @classmethod
    def from_tables(cls, t: dict[str, np.ndarray]) -> "ShardPlan":
        levels, shards, n, size = (int(v) for v in t["head"])
        return cls(levels, shards, n, size, *(np.asarray(t[k]) for k in ("dim", "split", "cell_lo", "cell_hi",
                                                                          "owner")))


def split_plan(position: np.ndarray, shards: int) -> tuple[ShardPlan, np.ndarray]:
    """Cut a map's photons (``position`` in the map's canonical order) into cells for ``shards``
    shards: (the plan, ``order``): ``order[a:b]`` are the canonical indices of the photons of the
    whole tree order's range [a, b), in the order the whole build leaves them at the cells' level;
    a shard builds its cells from ``order[photon_range(s)]``."""
    pos = np.ascontiguousarray(np.asarray(position, dtype=np.float32).reshape(-1, 3))
    if not np.array_equal(pos, np.asarray(position).reshape(-1, 3)):
        raise ValueError("split_plan: photon positions must be float32 values (the map stores them so)")
    n = len(pos)
    levels = top_levels(n, shards)
    top = (1 << levels) - 1
    span = 2 * top + 1                                   # the top nodes and the cells
    lo, hi = np.zeros(span, dtype=np.int64), np.zeros(span, dtype=np.int64)
    dim, split = np.full(span, -1, dtype=np.int64), np.zeros(span)
    order = np.arange(n, dtype=np.int32 if n < 2**31 else np.int64)
    size = tree_size(n)
    if n:
        # Comparing float32 coordinates orders them as their exact float64 values do, so the
        # selects permute as the whole build's; the extents are taken in float64 (knn._build).
        _build(pos, order, lo, hi, dim, split, size, top)
    else:
        lo[:], hi[:] = 0, 0
    if levels and (dim[:top] < 0).any():
        raise AssertionError("split_plan: a top node of the tree is a leaf; top_levels() should prevent it")
    cells = 1 << levels
    owner = (np.arange(cells) * shards // cells).astype(np.int64)
    plan = ShardPlan(levels, shards, n, size, dim[:top].copy(), split[:top].copy(), lo[top:].copy(),
                     hi[top:].copy(), owner)
    return plan, order


class Shard(Protocol):
    """What the caller asks of a shard (in process: ``PhotonShard``; on a cluster a remote one,
    distribution/shard_router.py): ``begin`` starts ``continue_search`` and returns the wait for
    it, so the caller asks every shard of a round before it waits for any."""

    def begin(self, p: np.ndarray, k: int, r2: float, heap: "Heap", walk: "Walk",
              rows: np.ndarray) -> Callable[[], None]: ...


@dataclass
class Heap:
    """The search state of m queries, as it travels between the caller and the shards: the max-heap
    of the k best (squared distance, slot), the count, and per slot the photon's whole tree index
    and payload (float32 direction and power)."""

    d2: np.ndarray      # (m, k) float64
    slot: np.ndarray    # (m, k) int64: heap position -> slot
    count: np.ndarray   # (m,) int64
    index: np.ndarray   # (m, k) int64: slot -> whole tree index
    payload: np.ndarray  # (m, k, 6) float32: slot -> direction, power

    @classmethod
    def empty(cls, m: int, k: int) -> "Heap":
        return cls(np.zeros((m, k)), np.zeros((m, k), dtype=np.int64), np.zeros(m, dtype=np.int64),
                   np.full((m, k), -1, dtype=np.int64), np.zeros((m, k, 6), dtype=np.float32))

    def take(self, rows: np.ndarray) -> "Heap":
        return Heap(self.d2[rows], self.slot[rows], self.count[rows], self.index[rows], self.payload[rows])

    def put(self, rows: np.ndarray, part: "Heap") -> None:
        self.d2[rows], self.slot[rows], self.count[rows] = part.d2, part.slot, part.count
        self.index[rows], self.payload[rows] = part.index, part.payload


@dataclass
class Walk:
    """Each query's pending stack over the plan's top levels (nodes, squared plane distances) and
    the cell its search enters next (-1: finished)."""

    node: np.ndarray    # (m, levels + 1) int64
    d2: np.ndarray      # (m, levels + 1) float64
    top: np.ndarray     # (m,) int64
    cell: np.ndarray    # (m,) int64

    @classmethod
    def start(cls, m: int, levels: int) -> "Walk":
        """At the root, at squared distance 0 (knn._search's first stack entry)."""
        return cls(np.zeros((m, levels + 1), dtype=np.int64), np.zeros((m, levels + 1)),
                   np.ones(m, dtype=np.int64), np.full(m, -1, dtype=np.int64))

    def take(self, rows: np.ndarray) -> "Walk":
        return Walk(self.node[rows], self.d2[rows], self.top[rows], self.cell[rows])

    def put(self, rows: np.ndarray, part: "Walk") -> None:
        self.node[rows], self.d2[rows], self.top[rows], self.cell[rows] = part.node, part.d2, part.top, part.cell

    def advance(self, plan: "ShardPlan", p: np.ndarray, k: int, r2: float, heap: "Heap", rows: np.ndarray) -> None:
        """Walk ``rows`` on to the next cell their search enters (in place)."""
        _advance(plan.dim, plan.split, (1 << plan.levels) - 1, np.asarray(rows, dtype=np.int64), p, k, r2,
                 heap.d2, heap.count, self.node, self.d2, self.top, self.cell)


class PhotonShard:
    """The photons of some cells of a sharded map, each cell's subtree of the whole tree built
    here (points and payload in tree order; no copy in canonical order is kept)."""

    def __init__(self, plan: ShardPlan, shard: int, position: np.ndarray, dir_pow: np.ndarray,
                 handed_over: bool = False):
        """``position``/``dir_pow``: this shard's photons, ``order[photon_range(shard)]`` of
        ``split_plan`` gathered from the canonical arrays. ``handed_over``: they are this shard's to
        keep (float64 and float32, C-contiguous): each cell's tree reorders its rows in place
        (``PhotonTree.in_place``) instead of copying them, the setup's peak (``gather``)."""
        self.plan, self.shard = plan, int(shard)
        a, b = plan.photon_range(shard)
        if len(position) != b - a:
            raise ValueError(f"shard {shard}: {len(position)} photons for its range of {b - a}")
        if not handed_over:
            position = np.array(position, dtype=np.float64, order="C")
            dir_pow = np.array(dir_pow, dtype=np.float32, order="C")
        self.cells: dict[int, tuple[int, PhotonTree]] = {}
        for c in plan.cells_of(shard):
            lo, hi = int(plan.cell_lo[c]) - a, int(plan.cell_hi[c]) - a
            t = PhotonTree.in_place(position[lo:hi], dir_pow[lo:hi], size=plan.cell_size)
            del t.perm   # the cell's own order back to canonical: no lookup reads it
            self.cells[int(c)] = (int(plan.cell_lo[c]), t)

    @classmethod
    def gather(cls, plan: ShardPlan, shard: int, order: np.ndarray, chunks: Iterable[dict[str, np.ndarray]]) -> "PhotonShard":
        """This shard's photons picked from the map's setup chunks (dicts of position, direction,
        power in canonical order, read one at a time, so only the shard's own photons and one chunk
        are held), then its cells built. ``order``: ``split_plan``'s whole order, or only this
        shard's range of it (``order[photon_range(shard)]``), so a caller can drop the rest first."""
        a, b = plan.photon_range(shard)
        want = order[a:b] if len(order) == plan.n else order
        if len(want) != b - a:
            raise ValueError(f"shard {shard}: an order of {len(order)} photons for a plan of {plan.n}")
        by_index = np.argsort(want, kind="stable")
        sorted_want = want[by_index]
        del want
        pos = np.empty((b - a, 3))
        dp = np.empty((b - a, 6), dtype=np.float32)
        start = 0
        for ch in chunks:
            m = len(ch["position"])
            i0, i1 = np.searchsorted(sorted_want, [start, start + m])
            at, rows = by_index[i0:i1], sorted_want[i0:i1] - start
            pos[at] = np.asarray(ch["position"], dtype=np.float32).reshape(-1, 3)[rows]
            dp[at, :3] = np.asarray(ch["direction"], dtype=np.float32).reshape(-1, 3)[rows]
            dp[at, 3:] = np.asarray(ch["power"], dtype=np.float32).reshape(-1, 3)[rows]
            start += m
            del ch, at, rows
        if start != plan.n:
            raise ValueError(f"shard {shard}: chunks hold {start} photons, the plan {plan.n}")
        del by_index, sorted_want   # not held while the cells build (the peak)
        return cls(plan, shard, pos, dp, handed_over=True)

    def __len__(self) -> int:
        return sum(len(t.position) for _, t in self.cells.values())

    def nbytes(self) -> int:
        return sum(t.position.nbytes + t.dir_pow.nbytes + t.lo.nbytes + t.hi.nbytes + t.dim.nbytes + t.split.nbytes
                   for _, t in self.cells.values())

    def begin(self, p: np.ndarray, k: int, r2: float, heap: Heap, walk: "Walk",
              rows: np.ndarray) -> Callable[[], None]:
        """In process: ``continue_search`` at once."""
        self.continue_search(p, k, r2, heap, walk, rows)
        return lambda: None

    def continue_search(self, p: np.ndarray, k: int, r2: float, heap: Heap, walk: "Walk",
                        rows: np.ndarray | None = None) -> None:
        """Continue the search of query ``rows`` (default: all) into their next cell (``walk.cell``,
        one of this shard's), updating ``heap`` and ``walk`` in place: the whole tree's search from
        the cell's root with the heap as it stood, then on along the top levels (the plan) while the
        next cell is this shard's too, so a query costs one hop per change of shard, not per cell."""
        plan = self.plan
        todo = np.arange(len(walk.cell)) if rows is None else np.asarray(rows, dtype=np.int64)
        if np.any(plan.owner[walk.cell[todo]] != self.shard):
            raise ValueError(f"shard {self.shard}: asked about a cell it does not hold")
        p = np.ascontiguousarray(p, dtype=np.float64)
        while len(todo):
            for c, (base, t) in self.cells.items():
                mine = todo[walk.cell[todo] == c]
                if len(mine):
                    _continue(t.position, t.dir_pow, t.lo, t.hi, t.dim, t.split, base, mine, p, int(k), float(r2),
                              heap.d2, heap.slot, heap.count, heap.index, heap.payload)
            walk.advance(plan, p, k, r2, heap, todo)
            todo = todo[(walk.cell[todo] >= 0) & (plan.owner[np.maximum(walk.cell[todo], 0)] == self.shard)]


STATE_ARRAYS = {   # a search state on the wire: name -> (dtype, shape in m rows, k, levels + 1)
    "query": ("<f8", ("m", 3)), "hd": ("<f8", ("m", "k")), "hslot": ("<i8", ("m", "k")),
    "count": ("<i8", ("m",)), "hindex": ("<i8", ("m", "k")), "payload": ("<f4", ("m", "k", 6)),
    "wnode": ("<i8", ("m", "d")), "wd2": ("<f8", ("m", "d")), "wtop": ("<i8", ("m",)), "wcell": ("<i8", ("m",)),
}
HEAP_ARRAYS = ("hd", "hslot", "count", "hindex", "payload")
WALK_ARRAYS = ("wnode", "wd2", "wtop", "wcell")


def state_arrays(p: np.ndarray | None, heap: Heap | None, walk: Walk) -> dict[str, np.ndarray]:
    """The search state of ``continue_search`` as named arrays. A request carries the query points
    and the walk, and the heap unless every row's is still empty (``heap`` None: a query's first
    cell, the common case, costs 72 bytes instead of ~48 k); a reply, the heap and the walk."""
    out = {"wnode": walk.node, "wd2": walk.d2, "wtop": walk.top, "wcell": walk.cell}
    if p is not None:
        out["query"] = p
    if heap is not None:
        out.update(hd=heap.d2, hslot=heap.slot, count=heap.count, hindex=heap.index, payload=heap.payload)
    return out


def from_state(a: dict[str, np.ndarray], k: int) -> tuple[np.ndarray | None, Heap, Walk]:
    """``state_arrays`` back, as writable copies (an empty heap where none was sent)."""
    c = {n: np.array(a[n]) for n in STATE_ARRAYS if n in a}
    walk = Walk(c["wnode"], c["wd2"], c["wtop"], c["wcell"])
    heap = (Heap(c["hd"], c["hslot"], c["count"], c["hindex"], c["payload"]) if "hd" in c
            else Heap.empty(len(walk.cell), k))
    return c.get("query"), heap, walk


def state_problems(a: dict[str, np.ndarray], k: int, plan: ShardPlan, shard: int | None) -> list[str]:
    """What is wrong with a search state from outside (each problem names its array), checked
    before any kernel: numba indexes the heap's slots and the walk's nodes unchecked. ``shard``:
    a request's receiving shard, whose cells ``wcell`` must name (its heap may be left out); None:
    a reply (heap and walk, any cell or -1)."""
    if not 1 <= k <= max(plan.n, 1):
        return [f"k: must be 1 to {plan.n} (the photons of the map), got {k}"]
    need = set(WALK_ARRAYS) | ({"query"} if shard is not None else set(HEAP_ARRAYS))
    if shard is not None and any(n in a for n in HEAP_ARRAYS):
        need |= set(HEAP_ARRAYS)
    missing = sorted(need - set(a))
    if missing:
        return [f"{', '.join(missing)}: missing from the search state"]
    m = len(a["wcell"])
    dims = {"m": m, "k": k, "d": plan.levels + 1}
    out = []
    for name in sorted(need):
        dt, shape = STATE_ARRAYS[name]
        v = a[name]
        want = tuple(dims.get(x, x) for x in shape)
        if v.dtype.str != dt or v.shape != want:
            out.append(f"{name}: expected {dt} of shape {want}, got {v.dtype.str} {v.shape}")
    if out or not m:
        return out
    if "query" in need and not np.isfinite(a["query"]).all():
        out.append("query: non-finite coordinates")
    if "count" in need and (a["count"].min() < 0 or a["count"].max() > k):
        out.append(f"count: values must be in [0, {k}]")
    if "hslot" in need and ((a["hslot"] < 0) | (a["hslot"] >= k)).any():
        out.append(f"hslot: values must be in [0, {k})")
    top, cell = a["wtop"], a["wcell"]
    if top.min() < 0 or top.max() > plan.levels + 1:
        out.append(f"wtop: values must be in [0, {plan.levels + 1}]")
    if ((a["wnode"] < 0) | (a["wnode"] >= 2 * plan.cells - 1)).any():
        out.append(f"wnode: values must be in [0, {2 * plan.cells - 1})")
    if shard is not None and not (((cell >= 0) & (cell < plan.cells)).all()
                                  and (plan.owner[np.clip(cell, 0, plan.cells - 1)] == shard).all()):
        out.append(f"wcell: every row must name a cell of shard {shard}")
    if shard is None and ((cell < -1) | (cell >= plan.cells)).any():
        out.append(f"wcell: values must be in [-1, {plan.cells})")
    return out


class ShardedTree:
    """The caller's half: the plan's top levels and the shards (objects with ``continue_search``,
    in process or behind a router), with the lookups of ``PhotonTree`` answered bit for bit."""

    def __init__(self, plan: ShardPlan, shards: list[Shard]):
        if len(shards) != plan.shards:
            raise ValueError(f"{len(shards)} shards for a plan of {plan.shards}")
        self.plan, self.shards = plan, shards
        self.hops = 0            # shard visits of queries, summed (bytes per lookup: bench)
        self.queries = 0

    def search(self, p: np.ndarray, k: int, r2: float) -> Heap:
        """The k nearest photons to each row of ``p`` within sqrt(r2), as the whole tree's search
        leaves its heap."""
        plan = self.plan
        p = np.ascontiguousarray(p, dtype=np.float64).reshape(-1, 3)
        m = len(p)
        heap = Heap.empty(m, k)
        walk = Walk.start(m, plan.levels)
        self.queries += m
        if not plan.n:
            return heap
        walk.advance(plan, p, k, r2, heap, np.arange(m))
        while True:
            going = walk.cell >= 0
            if not going.any():
                return heap
            self.hops += int(going.sum())
            owner = np.where(going, plan.owner[np.maximum(walk.cell, 0)], -1)
            waits = [self.shards[s].begin(p, k, r2, heap, walk, np.nonzero(owner == s)[0])
                     for s in np.unique(owner[going])]
            for wait in waits:
                wait()

    def flux_density(self, p: np.ndarray, n: np.ndarray, k: int, max_radius: float, filt: int,
                     cone_k: float) -> tuple[np.ndarray, np.ndarray]:
        """``PhotonTree.flux_density`` of the whole map, bit for bit."""
        m = len(p)
        out, found = np.zeros((m, 3)), np.zeros(m, dtype=np.int64)
        if m and self.plan.n:
            k = int(min(k, self.plan.n))
            heap = self.search(p, k, float(max_radius) * float(max_radius))
            _finish_estimate(heap.d2, heap.slot, heap.count, heap.payload,
                             np.ascontiguousarray(n, dtype=np.float64), k, float(max_radius), int(filt),
                             float(cone_k), out, found)
        return out, found

    def kth_distance(self, p: np.ndarray, k: int, skip_zero: bool) -> tuple[np.ndarray, np.ndarray]:
        """``PhotonTree.kth_distance`` of the whole map, bit for bit."""
        m = len(p)
        kk = int(k + (1 if skip_zero else 0))
        d = np.full((m, kk), np.inf)
        if m and self.plan.n:
            heap = self.search(p, min(kk, self.plan.n), np.inf)
            _sorted_distances(heap.d2, heap.count, d)
        return (d[:, 1:] if skip_zero else d), d


@dataclass
class Sharding:
    """How a photon map node holds its photons: ``count`` shards; ``mine`` the one this process
    keeps (None: all of them, in process); ``peer(plan, s)`` reaches shard s held elsewhere (a
    cluster's router; unused in process)."""

    count: int = 1
    mine: int | None = None
    peer: Callable[[ShardPlan, int], Shard] | None = None
    # Called with this process's shard as soon as it is built, before any lookup: a cluster starts
    # serving it there, since the map's own diagnostics (finish_setup) already search every shard.
    on_built: Callable[[PhotonShard], None] | None = None

    def build(self, chunks: Sequence[dict[str, np.ndarray]]) -> "ShardedPhotonMap":
        """Split the map's photons (its setup chunks in index order: position, direction, power)
        and keep this process's shards. Holding one shard, the chunks are read twice, one at a time
        (any sequence: the fan-out's decodes each from Redis when asked, distribution/fanout.py):
        first the positions alone (float32 copies, 12 bytes a photon of the whole map, the split's
        order 4 more), then this shard's photons; never the whole map's payload at once."""
        if self.mine is None:
            pos = stored_positions(chunks)
            cat = {f: np.concatenate([np.asarray(c[f], dtype=np.float32).reshape(-1, 3) for c in chunks])
                   if len(chunks) else np.zeros((0, 3), dtype=np.float32) for f in ("direction", "power")}
            return ShardedPhotonMap.in_process(pos, cat["direction"], cat["power"], self.count)
        if self.peer is None:
            raise ValueError("a sharded map holding one shard needs a way to reach the others (peer)")
        pos = stored_positions(chunks)
        plan, order = split_plan(pos, self.count)
        probes = probe_positions(pos)
        del pos
        a, b = plan.photon_range(self.mine)
        want = order[a:b].copy()     # this shard's range only: the whole order is dropped first
        del order
        own = PhotonShard.gather(plan, self.mine, want, chunks)
        del want
        if self.on_built is not None:
            self.on_built(own)
        parts = [own if s == self.mine else self.peer(plan, s) for s in range(self.count)]
        return ShardedPhotonMap(ShardedTree(plan, parts), probes)


def stored_positions(chunks: Iterable[dict[str, np.ndarray]]) -> np.ndarray:
    """The float32 positions of every photon of the setup chunks, in order, each chunk read once
    and copied out of it (so no chunk outlives its turn); (0, 3) for none."""
    parts = [np.array(np.asarray(c["position"], dtype=np.float32).reshape(-1, 3)) for c in chunks]
    # Not np.concatenate: each copy is freed as soon as it is moved (the pages of ``out`` are only
    # touched as they are written), last first, since the allocator gives memory back to the
    # system from the top of its heap, where the last copies lie: the positions are not held twice.
    out = np.empty((sum(len(x) for x in parts), 3), dtype=np.float32)
    at = len(out)
    for i in range(len(parts) - 1, -1, -1):
        at -= len(parts[i])
        out[at:at + len(parts[i])] = parts[i]
        parts[i] = None
    return out


class ShardedPhotonMap:
    """A photon map whose photons live in shards: the lookups ``PhotonMapOp.compute`` and its
    diagnostics use (``flux_density``, ``probe_distances``, ``probe_density``), answered as the
    unsharded ``PhotonMap`` answers them. Keeps only the plan and the probe points (2048)."""

    def __init__(self, tree: ShardedTree, probe_points: np.ndarray):
        self.sharded = tree
        self.probe_points = np.asarray(probe_points, dtype=np.float64).reshape(-1, 3)

    @classmethod
    def in_process(cls, position: np.ndarray, direction: np.ndarray, power: np.ndarray, shards: int,
                   probes: int = 2048) -> "ShardedPhotonMap":
        """Split a map's photons and build every shard in this process (tests, the bench)."""
        pos = np.asarray(position, dtype=np.float32).reshape(-1, 3)
        dp = np.hstack([np.asarray(direction, dtype=np.float32).reshape(-1, 3),
                        np.asarray(power, dtype=np.float32).reshape(-1, 3)])
        plan, order = split_plan(pos, shards)
        parts: list[Shard] = []
        for s in range(shards):
            a, b = plan.photon_range(s)
            idx = order[a:b]
            parts.append(PhotonShard(plan, s, pos[idx].astype(np.float64), dp[idx], handed_over=True))
        return cls(ShardedTree(plan, parts), probe_positions(pos, probes))

    @property
    def tree(self) -> ShardedTree | None:
        return self.sharded if self.sharded.plan.n else None

    def __len__(self) -> int:
        return self.sharded.plan.n

    def nbytes(self) -> int:
        return sum(s.nbytes() for s in self.sharded.shards if isinstance(s, PhotonShard))

    def flux_density(self, p: np.ndarray, n: np.ndarray, k: int, max_radius: float,
                     filter: str = "cone", cone_k: float = 1.1, counts: bool = False):
        if self.tree is None:
            out, found = np.zeros((len(p), 3)), np.zeros(len(p), dtype=np.int64)
        else:
            out, found = self.sharded.flux_density(p, n, k, max_radius, FILTER_CODES[filter], cone_k)
        return (out, found) if counts else out

    def probe_distances(self, k: int, probes: int = 2048) -> np.ndarray:
        if len(self) < 2:
            return np.full((len(self), k), np.inf)
        return self.sharded.kth_distance(self.probe_points[:probes], k, skip_zero=True)[0]

    def probe_density(self, k: int, max_radius: float, probes: int = 2048,
                      distances: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        dist = self.probe_distances(k, probes) if distances is None else distances
        return (dist <= max_radius).sum(axis=1), dist[:, k - 1]


def probe_positions(position: np.ndarray, probes: int = 2048) -> np.ndarray:
    """The stored photons ``PhotonMap.probe_distances`` probes at (evenly spaced in canonical order)."""
    m = len(position)
    at = np.unique(np.linspace(0, m - 1, min(probes, m)).astype(np.int64)) if m else np.zeros(0, dtype=np.int64)
    # the rows first, then float64 (exact either way): a float64 copy of every position would be
    # the sharded setup's peak (24 bytes a photon of the whole map)
    return np.asarray(np.asarray(position).reshape(-1, 3)[at], dtype=np.float64)


# Kernels ------------------------------------------------------------------------------------------
# _continue and _advance together are knn._search cut at the cells' level: the same pushes, the
# same bounds, the same order (tests/test_photon_shards.py checks the bits against PhotonTree).

@jit
def _advance(dim, split, first_cell, rows, p, k, r2, hd, count, st_node, st_d2, st_top, cell):
    """Walk each of ``rows``' pending top-level stack to the next cell its search enters (-1: done)."""
    for row in rows:
        cell[row] = -1
        top = st_top[row]
        x, y, z = p[row, 0], p[row, 1], p[row, 2]
        while top > 0 and cell[row] < 0:
            top -= 1
            node = st_node[row, top]
            bound = hd[row, 0] if count[row] == k else r2
            if st_d2[row, top] > bound:
                continue
            while node < first_cell:
                ax = dim[node]
                q = x if ax == 0 else (y if ax == 1 else z)
                diff = q - split[node]
                near = 2 * node + 1 if diff < 0 else 2 * node + 2
                far = 2 * node + 2 if diff < 0 else 2 * node + 1
                bound = hd[row, 0] if count[row] == k else r2
                if diff * diff <= bound:
                    st_node[row, top] = far
                    st_d2[row, top] = diff * diff
                    top += 1
                node = near
            cell[row] = node - first_cell
        st_top[row] = top


@jit
def _continue(pos, dir_pow, lo, hi, dim, split, base, rows, p, k, r2, hd, hslot, count, index, payload):
    """knn._descend from the cell's root for each of ``rows``, its heap carried (the cell's root
    is entered by descent: its stack entry at distance 0 passes any bound, as above it would)."""
    st_node = np.empty(128, dtype=np.int64)
    st_d2 = np.empty(128)
    for row in rows:
        count[row] = _descend(pos, lo, hi, dim, split, p[row, 0], p[row, 1], p[row, 2], k, r2, hd[row], hslot[row],
                              count[row], st_node, st_d2, base, dir_pow, index[row], payload[row], True)


@jit
def _finish_estimate(hd, hslot, count, payload, n, k, max_radius, filt, cone_k, out, found):
    """knn._estimate's sum over the final heaps, in heap order (the same ``knn._density``)."""
    norm_cone = 1.0 / (1.0 - 2.0 / (3.0 * cone_k))
    for row in range(hd.shape[0]):
        c = count[row]
        found[row] = c
        if c:
            _density(hd[row], hslot[row], c, k, payload[row], n[row, 0], n[row, 1], n[row, 2], max_radius, filt,
                     cone_k, norm_cone, out[row])


@jit
def _sorted_distances(hd, count, d):
    for row in range(hd.shape[0]):
        c = count[row]
        srt = np.sort(hd[row, :c])
        for j in range(c):
            d[row, j] = math.sqrt(srt[j])


__all__ = ["HEAP_ARRAYS", "LEAF", "STATE_ARRAYS", "WALK_ARRAYS", "Heap", "PhotonShard", "ShardPlan", "ShardedPhotonMap", "ShardedTree", "Sharding", "Walk", "from_state", "probe_positions", "state_arrays", "state_problems",
           "split_plan", "stored_positions", "top_levels"]
