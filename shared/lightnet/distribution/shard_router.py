"""A sharded photon map over Redis: each replica holds one shard and reaches the others' cells.

A node with ``shards: k`` has k x replicas replica slots; slot i holds shard i % k
(``NodeSpec.shard_of``). Every replica answers the node's requests as before (the renderer's mux
picks any of them) and is the caller of each lookup (lighting/photons/shards.py): it walks the top
levels of the map's tree and continues the search on its own shard in process, or asks the
shard that owns the next cell over that shard's stream ``ln:{SID:n:NODE:s<j>}``, read in one
consumer group by every replica of shard j (``ShardHost``), so a shard's replicas share its
searches and a dead one's pending entries are redone by a sibling. The request carries the
search state (the query point, the walk, and the heap with its photons' indices and payload
unless it is still empty), the reply the heap and walk as the shard left them; nothing else of a
shard ever crosses the wire.

A shard is served from the moment it is built, inside ``finish_setup``: the map's own
diagnostics already search every shard.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np
import redis

from ..errors import CodecError, PermanentError
from ..lighting.photons.shards import Heap, PhotonShard, ShardPlan, Walk, from_state, state_arrays, state_problems
from .channel import Channel
from .codec import Header, encode
from .host import RequestHost
from .keys import SessionKeys
from .worker import Delivery, Reply, StreamWorker

ALL_ARRAYS = "all"   # a reply's meta["arrays"]: the channel hands back every array, not a radiance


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
        self.compute_seconds = 0.0
        streams = [self.stream]
        self.worker = StreamWorker(r, consumer, lambda: streams, self._handle, keys.dead, threads=threads,
                                   idle_ms=idle_ms, max_deliveries=max_deliveries, on_dead=self._on_dead,
                                   name=f"shard-{node}-{shard.shard}", session_key=keys.record)

    def _receiver(self) -> str:
        return f"shard {self.shard.shard} of {self.network}/{self.node}"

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
        reply = Header("result", self.network, self.node, h.bundle_id, attempt=d.delivered - 1, trace_id=h.trace_id)
        out = state_arrays(None, heap, walk)
        return h.reply_to, encode(reply, out, {"arrays": ALL_ARRAYS, "worker": self.consumer})


def shard_streams(keys: SessionKeys, node: str, shards: int) -> list[str]:
    """The streams of a sharded node's shards (none for an unsharded one)."""
    return [keys.shard(node, j) for j in range(shards)] if shards > 1 else []
