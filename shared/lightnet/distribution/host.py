"""The server half-wrapper: serves a node's request bundles with the real LightOp (or a Mux).

The op never sees Redis: the host decodes a bundle, calls ``op.compute`` on a thread of its pool,
and writes the result to the caller's reply stream with its queue fill level piggybacked (the
paper's load information). Bundles that cannot be decoded, or that belong to another network or
node, are dead-lettered at once; a caller waiting on one gets an error reply, not silence.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np
import redis

from ..cpuclock import thread_cpu
from ..errors import BlobMissing, CodecError, PermanentError
from ..lighting.bundle import RequestBundle, table_sizes
from ..lighting.facade import LightOp
from . import blobs
from .channel import set_trace
from ..lighting.bundle import reply_radiance
from .codec import Header, decode, encode, request_arrays
from .keys import SessionKeys
from .worker import Delivery, Reply, StreamWorker


def request_message(d: Delivery, max_bytes: int, keys: SessionKeys, network: str, node: str,
                    what: str = "bundle", at: str | None = None):
    """(header, message) of delivery ``d`` if it decodes to a request for ``network``/``node`` whose
    reply stream is one of this session's; else PermanentError naming the field (``what``: the
    message's name in it, ``at``: who received it). OpHost's bundles and ShardHost's searches."""
    try:
        msg = decode(d.fields.get(b"b"), max_bytes)
    except CodecError as exc:
        raise PermanentError(f"undecodable {what}: {exc}") from None
    h = msg.header
    if h.kind != "request":
        raise PermanentError(f"h.kind: expected request, got {h.kind!r}")
    if h.network != network or h.node != node:
        raise PermanentError(f"h.network/h.node: {what} for {h.network}/{h.node} reached {at or f'{network}/{node}'}")
    if not h.reply_to.startswith(keys.replies):
        raise PermanentError(f"h.reply_to: {h.reply_to!r} is not a reply stream of this session")
    return h, msg


class RequestHost:
    """What a host of a node's requests does whatever it serves (OpHost: bundles for the op;
    distribution/shard_router.py's ShardHost: searches of a photon map's shard): run its
    StreamWorker, check each request's header, and answer a dead letter with an error reply.
    Subclasses set ``worker``, ``keys``, ``network``, ``node``, ``consumer``, ``max_bytes``."""

    WHAT = "bundle"   # the request's name in error messages

    def start(self):
        self.worker.start()
        return self

    def stop(self) -> None:
        self.worker.stop()

    def _receiver(self) -> str | None:
        return None   # who received a misrouted request, in its error (default network/node)

    def _header(self, d: Delivery):
        """The decoded message if it is a request for this node whose reply stream we may write."""
        return request_message(d, self.max_bytes, self.keys, self.network, self.node, self.WHAT, self._receiver())

    def _on_dead(self, d: Delivery, reason: str) -> Reply:
        try:  # a request with bad contents but a trustworthy header still gets its error reply
            h, _ = self._header(d)
        except PermanentError:
            return None  # nobody we can trust to tell
        err = Header("error", self.network, self.node, h.bundle_id, attempt=d.delivered - 1, trace_id=h.trace_id)
        return h.reply_to, encode(err, None, {"reason": reason, "worker": self.consumer})


class OpHost(RequestHost):
    """Hosts ``op`` for node ``node`` of ``network``: consumes ``streams()`` in the node's group."""

    def __init__(self, r: redis.Redis, keys: SessionKeys, network: str, node: str, op: LightOp, consumer: str,
                 streams: Callable[[], list[str]], reclaim_streams: Callable[[], list[str]] | None = None,
                 threads: int = 1, idle_ms: int = 5000, max_deliveries: int = 3, max_bytes: int = 64 << 20,
                 preferred: int = 8192):
        self.keys = keys
        self.network = network
        self.node = node
        self.op = op
        self.consumer = consumer
        self.max_bytes = max_bytes
        self.preferred = preferred
        # A mux has no scene: it forwards to replicas, whose hosts check the ranges.
        self.tables = table_sizes(op.scene) if getattr(op, "scene", None) is not None else {}
        self.compute_seconds = 0.0
        self.requests = 0
        # The cost model's measures (cluster/cost_model.py): CPU seconds in op.compute (this thread's
        # and its pool tasks', cpuclock.py), and the bytes each way as the codec frames them: the
        # whole message (wire_*) and its arrays' data buffers (bytes_*). A blob request counts its
        # reference message and the blob's (fetched once per process, counted for each node it feeds).
        self.cpu_seconds = 0.0
        self.bytes_in = self.bytes_out = self.wire_in = self.wire_out = 0
        self._count_lock = threading.Lock()   # the pool's threads add to these together
        self.r = r
        self.worker = StreamWorker(r, consumer, streams, self._handle, keys.dead, threads=threads,
                                   idle_ms=idle_ms, max_deliveries=max_deliveries,
                                   reclaim_streams=reclaim_streams, on_dead=self._on_dead,
                                   name=f"host-{node}", session_key=keys.record)


    def _request(self, d: Delivery):
        h, msg = self._header(d)
        raw = d.fields.get(b"b")
        with self._count_lock:
            self.wire_in += len(raw)
            self.bytes_in += sum(a.nbytes for a in msg.arrays.values())
        blob = msg.meta.get("blob")
        try:
            if blob is None:
                arrays = request_arrays(msg, needs=())
            elif not (isinstance(blob, str) and blob.startswith(self.keys.all_blobs) and len(blob) < 512):
                raise PermanentError(f"m.blob: {str(blob)[:80]!r} is not a blob of this session")
            else:
                arrays = blobs.CACHE.arrays(self.r, blob, self.max_bytes)
                wire, data = blobs.CACHE.sizes(blob)   # what the blob carried, for every node it feeds
                with self._count_lock:
                    self.wire_in += wire
                    self.bytes_in += data
        except CodecError as exc:
            raise PermanentError(f"bad request bundle: {exc}") from None
        except BlobMissing as exc:
            raise PermanentError(str(exc)) from None
        # Sent inline in the wire dtypes, the values are wire-rounded and these arrays (request_arrays'
        # copies) are this bundle's own: the node's boundary need not round them again. A blob's
        # arrays are shared by every host of the process, so each op still gets copies of its own.
        rounded = blob is None and all(a.dtype == RequestBundle.WIRE[f] for f, a in msg.arrays.items()
                                       if f in RequestBundle.WIRE)
        bundle = RequestBundle.from_arrays(arrays, at_wire=rounded)
        try:   # the compact wire carries only what the op reads: a field it needs must be there
            bundle.require(self.op.reads, f"node {self.node!r}")
        except CodecError as exc:
            raise PermanentError(f"bad request bundle: {exc}") from None
        # Before any kernel: numba indexes the scene's tables unchecked, so a bad id would read or
        # write past an array (a segfault kills the worker, and then each sibling that redoes it).
        # A blob asked of several nodes is checked once per host and fetch: the mark lives on the
        # cache entry, so a blob fetched again (its contents may have changed) is checked again.
        if blob is None or not blobs.CACHE.is_checked(blob, arrays, self):
            problems = bundle.problems(self.tables)
            if problems:
                raise PermanentError("bad request bundle: " + "; ".join(problems))
            if blob is not None:
                blobs.CACHE.mark_checked(blob, arrays, self)
        return h, bundle

    def _handle(self, d: Delivery) -> Reply:
        h, bundle = self._request(d)
        t, c = time.perf_counter(), thread_cpu()
        set_trace(h.trace_id)  # nested calls this op makes carry the caller's trace id
        try:
            res = np.asarray(self.op.compute(bundle), dtype=np.float64)
        finally:
            set_trace(None)
            with self._count_lock:
                self.cpu_seconds += thread_cpu() - c
        with self._count_lock:
            self.compute_seconds += time.perf_counter() - t
            self.requests += len(bundle)
        if res.shape != (len(bundle), 3):
            raise RuntimeError(f"op {self.node} returned shape {res.shape} for {len(bundle)} requests")
        meta = {"fill": self.worker.fill(), "worker": self.consumer, "preferred": self.preferred}
        reply = Header("result", self.network, self.node, h.bundle_id, attempt=d.delivered - 1, trace_id=h.trace_id)
        # float32 where exact: the op's boundary rounded it so (facade.py, LightOp.RESULT)
        radiance = reply_radiance(res)
        out = encode(reply, {"radiance": radiance}, meta)
        with self._count_lock:
            self.bytes_out += radiance.nbytes
            self.wire_out += len(out)
        return h.reply_to, out
