"""A sharded photon map over Redis: each replica holds one shard and reaches the others' cells.

A node with ``shards: k`` has k x replicas replica slots; slot i holds shard i % k
(``NodeSpec.shard_of``). Every replica answers the node's requests (a caller's ``ShardMux`` sends
each to a replica of the shard owning its position, below) and is the caller of each lookup
(lighting/photons/shards.py): it walks the top levels of the map's tree and continues the search on its own shard in process, or asks the
shard that owns the next cell over that shard's stream ``ln:{SID:n:NODE:s<j>}``, read in one
consumer group by every replica of shard j (``ShardHost``), so a shard's replicas share its
searches and a dead one's pending entries are redone by a sibling. The request carries the
search state (the query point, the walk, and the heap with its photons' indices and payload
unless it is still empty), the reply the heap and walk as the shard left them; nothing else of a
shard ever crosses the wire.

A shard is served from the moment it is built, inside ``finish_setup``: the map's own
diagnostics already search every shard.

Routing by position: a replica that has built its shard publishes the split plan once in the
session (``SessionKeys.shard_plans``, a control key of the session's slot, one HSET). A caller's
mux (``ShardMux``) reads it once, finds the cell each request's position lies in (the cell a
search enters first: the top levels' near sides) and sends each request to a replica of the shard
owning that cell, so a lookup's first visit stays in that replica's process. Until the plan is
published (or if it cannot be read) the mux picks any replica as ``Mux`` does; the image is the
same bits either way, routing changes only where the searches run.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import Future
from typing import Callable

import numpy as np
import redis

from ..errors import CodecError, PermanentError
from ..lighting.bundle import RequestBundle
from ..lighting.photons.shards import Heap, PhotonShard, ShardPlan, Walk, from_state, state_arrays, state_problems
from .channel import Channel
from .codec import Header, decode, encode
from .guard import live_call
from .host import RequestHost
from .keys import SessionKeys
from .proxy import Mux, _merge
from .worker import Delivery, Reply, StreamWorker

log = logging.getLogger(__name__)

ALL_ARRAYS = "all"   # a reply's meta["arrays"]: the channel hands back every array, not a radiance
PLAN_RETRY = 0.5     # seconds between a caller's reads of a plan not yet published


class RemoteShard:
    """The caller's handle on shard ``shard`` of ``node``: ``begin`` sends a round of searches to its
    stream and returns the wait for their reply (lighting/photons/shards.py ``Shard``)."""

    def __init__(self, channel: Channel, keys: SessionKeys, node: str, shard: int, plan: ShardPlan,
                 timeout: float = 600.0):
        self.channel, self.node, self.shard, self.plan = channel, node, int(shard), plan
        self.stream = keys.shard(node, shard)
        self.timeout = timeout
        self.bytes_out = self.bytes_in = self.rows = 0
        self._lock = threading.Lock()

    def begin(self, p: np.ndarray, k: int, r2: float, heap: Heap, walk: Walk,
              rows: np.ndarray) -> Callable[[], None]:
        part, w_part = heap.take(rows), walk.take(rows)
        fresh = not part.count.any()   # every row's first cell: no heap to send
        arrays = state_arrays(np.ascontiguousarray(p[rows], dtype=np.float64), None if fresh else part, w_part)
        arrays["k"] = np.array([k], dtype=np.int64)
        arrays["r2"] = np.array([r2], dtype=np.float64)
        fut = self.channel.send(self.stream, self.node, arrays, len(p))
        sent = sum(a.nbytes for a in arrays.values())

        def wait() -> None:
            got = fut.result(timeout=self.timeout)
            problems = state_problems(got, k, self.plan, None) if isinstance(got, dict) else ["not a search state"]
            if problems:
                raise CodecError(f"shard {self.shard} of {self.node}: bad reply: " + "; ".join(problems))
            _, h, w = from_state(got, k)
            if len(w.cell) != len(rows):
                raise CodecError(f"shard {self.shard} of {self.node}: {len(w.cell)} rows back for {len(rows)}")
            heap.put(rows, h)
            walk.put(rows, w)
            with self._lock:
                self.bytes_out += sent
                self.bytes_in += sum(a.nbytes for a in got.values())
                self.rows += len(rows)
        return wait


class ShardHost(RequestHost):
    """Serves one shard's searches (``PhotonShard.continue_search``) from its stream."""

    WHAT = "shard request"

    def __init__(self, r: redis.Redis, keys: SessionKeys, network: str, node: str, shard: PhotonShard,
                 consumer: str, threads: int = 1, idle_ms: int = 5000, max_deliveries: int = 3,
                 max_bytes: int = 64 << 20):
        self.keys, self.network, self.node, self.shard = keys, network, node, shard
        self.consumer, self.max_bytes = consumer, max_bytes
        self.stream = keys.shard(node, shard.shard)
        self.requests = 0
        # searches asked once the session's lighting is ready (the frames'; the rest are the map's
        # diagnostics in finish_setup): what routing by position saves (bench, tests)
        self.frame_requests = 0
        self._frames = False
        self.r = r
        self.compute_seconds = 0.0
        streams = [self.stream]
        self.worker = StreamWorker(r, consumer, lambda: streams, self._handle, keys.dead, threads=threads,
                                   idle_ms=idle_ms, max_deliveries=max_deliveries, on_dead=self._on_dead,
                                   name=f"shard-{node}-{shard.shard}", session_key=keys.record)

    def _receiver(self) -> str:
        return f"shard {self.shard.shard} of {self.network}/{self.node}"

    def stop(self) -> None:
        super().stop()
        log.info("session %s: shard %d of %s: %d searches over its stream, %d of them in frames",
                 self.keys.session, self.shard.shard, self.node, self.requests, self.frame_requests)

    def _handle(self, d: Delivery) -> Reply:
        h, msg = self._header(d)
        a = msg.arrays
        try:
            k, r2 = int(a["k"][0]), float(a["r2"][0])
        except (KeyError, IndexError, TypeError, ValueError):
            raise PermanentError("bad shard request: k, r2: missing") from None
        problems = state_problems(a, k, self.shard.plan, self.shard.shard)
        if problems or not (r2 >= 0):
            raise PermanentError("bad shard request: " + "; ".join(problems or [f"r2: must be >= 0, got {r2}"]))
        p, heap, walk = from_state(a, k)
        t = time.perf_counter()
        self.shard.continue_search(p, k, r2, heap, walk)
        self.compute_seconds += time.perf_counter() - t
        self.requests += len(p)
        if self._frames or self.r.hget(self.keys.state, "lighting") == b"ready":   # one HGET a request until then
            self._frames = True
            self.frame_requests += len(p)
        reply = Header("result", self.network, self.node, h.bundle_id, attempt=d.delivered - 1, trace_id=h.trace_id)
        out = state_arrays(None, heap, walk)
        return h.reply_to, encode(reply, out, {"arrays": ALL_ARRAYS, "worker": self.consumer})


def shard_streams(keys: SessionKeys, node: str, shards: int) -> list[str]:
    """The streams of a sharded node's shards (none for an unsharded one)."""
    return [keys.shard(node, j) for j in range(shards)] if shards > 1 else []


def publish_plan(r: redis.Redis, keys: SessionKeys, network: str, node: str, plan: ShardPlan) -> None:
    """Write ``node``'s split plan into the session (every replica writes the same bytes; only while
    the session lives, guard.py), for the callers' muxes to route by position."""
    blob = encode(Header("data", network, node, "shard-plan"), plan.tables())
    live_call(r, keys.record, "hset", keys.shard_plans, node, blob)


def read_plan(r: redis.Redis, keys: SessionKeys, node: str, shards: int,
              max_bytes: int = 64 << 20) -> ShardPlan | None:
    """``node``'s published plan, or None while none is (or the one there is not a plan of
    ``shards`` shards: routing is only an optimisation, so a bad one is ignored, and logged)."""
    raw = r.hget(keys.shard_plans, node)
    if raw is None:
        return None
    try:
        plan = ShardPlan.from_tables(decode(raw, max_bytes).arrays)
        top, cells = (1 << plan.levels) - 1, 1 << plan.levels
        if (plan.shards != shards or plan.dim.shape != (top,) or plan.split.shape != (top,)
                or plan.owner.shape != (cells,) or ((plan.owner < 0) | (plan.owner >= shards)).any()
                or ((plan.dim < 0) | (plan.dim > 2)).any()):
            raise CodecError(f"not a plan of {shards} shards")
    except (CodecError, KeyError, ValueError, TypeError) as e:
        log.warning("shard plan of %s: ignored (%s); bundles go to any replica", node, e)
        return None
    return plan


def owners(plan: ShardPlan, position: np.ndarray) -> np.ndarray:
    """The shard owning the cell each row of ``position`` lies in: the cell its search enters first
    (``_advance`` from an empty heap takes the near side, ``diff < 0`` left, at every top node)."""
    p = np.asarray(position, dtype=np.float64).reshape(-1, 3)
    node = np.zeros(len(p), dtype=np.int64)
    rows = np.arange(len(p))
    for _ in range(plan.levels):   # a few levels; each a whole-array step over the rows
        node = 2 * node + 1 + (p[rows, plan.dim[node]] - plan.split[node] >= 0)
    return plan.owner[node - ((1 << plan.levels) - 1)]


class ShardMux(Mux):
    """The mux in front of a sharded photon map's replicas (slot i holds shard i % shards): each
    request goes to a replica of the shard owning its position's cell, chosen among that shard's
    replicas by the mux's strategy; results come back in the bundle's order."""

    def __init__(self, name: str, targets: list, shards: int, plan: Callable[[], ShardPlan | None],
                 strategy: str = "least-depth", **kw):
        super().__init__(name, targets, strategy, **kw)
        self.shards = int(shards)
        self._load, self._plan, self._tried = plan, None, -1e9
        self.routed = self.unrouted = 0   # requests sent by position / to any replica (no plan yet)

    def plan(self) -> ShardPlan | None:
        if self._plan is None and time.monotonic() - self._tried > PLAN_RETRY:
            self._tried = time.monotonic()
            try:
                self._plan = self._load()
            except redis.RedisError as e:
                log.warning("shard plan of %s: not read (%s); bundles go to any replica", self.name, e)
        return self._plan

    def _pick(self, shard: int):
        """A replica of ``shard``: a live one by the strategy, else any live replica (a sibling
        shard's holder reaches the shard over its stream, only slower)."""
        mine = [t for i, t in enumerate(self.targets) if i % self.shards == shard]
        live = [t for t in mine if t.alive()]
        if not live:
            return self._choose()
        if len(live) == 1 or self.strategy != "round-robin":
            return min(live, key=lambda t: (t.inflight >= t.window, t.depth() + t.inflight, t.sent))
        with self._lock:
            return live[next(self._rr) % len(live)]

    def _route(self, bundle: RequestBundle) -> Future:
        plan = self.plan() if bundle.position is not None else None
        if plan is None or not len(bundle):
            self.unrouted += len(bundle)
            return super()._route(bundle)
        own = owners(plan, bundle.position)
        order = np.argsort(own, kind="stable")   # each shard's rows one run, in the bundle's order
        runs = np.flatnonzero(np.diff(own[order])) + 1
        futs, parts = [], np.split(order, runs)
        for rows in parts:
            target = self._pick(int(own[rows[0]]))
            size = max(1, int(target.preferred))
            for a in range(0, len(rows), size):
                futs.append(target.submit(bundle.subset(rows[a:a + size])))
        self.routed += len(bundle)
        if len(futs) == 1:
            return futs[0]
        self.splits += 1
        merged, out = _merge(futs), Future()
        inverse = np.empty_like(order)
        inverse[order] = np.arange(len(order))

        def done(f: Future) -> None:
            if f.exception() is not None:
                out.set_exception(f.exception())
            else:
                out.set_result(f.result()[inverse])
        merged.add_done_callback(done)
        return out
