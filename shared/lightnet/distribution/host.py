"""The server half-wrapper: serves a node's request bundles with the real LightOp (or a Mux).

The op never sees Redis: the host decodes a bundle, calls ``op.compute`` on a thread of its pool,
and writes the result to the caller's reply stream with its queue fill level piggybacked (the
paper's load information). Bundles that cannot be decoded, or that belong to another network or
node, are dead-lettered at once; a caller waiting on one gets an error reply, not silence.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import redis

from ..errors import BlobMissing, CodecError, PermanentError
from ..lighting.bundle import RequestBundle, table_sizes
from ..lighting.facade import LightOp
from . import blobs
from .channel import set_trace
from ..lighting.bundle import reply_radiance
from .codec import Header, decode, encode, request_arrays
from .keys import SessionKeys
from .worker import Delivery, Reply, StreamWorker


class OpHost:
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
        self.r = r
        self.worker = StreamWorker(r, consumer, streams, self._handle, keys.dead, threads=threads,
                                   idle_ms=idle_ms, max_deliveries=max_deliveries,
                                   reclaim_streams=reclaim_streams, on_dead=self._on_dead,
                                   name=f"host-{node}", session_key=keys.record)

    def start(self) -> "OpHost":
        self.worker.start()
        return self

    def stop(self) -> None:
        self.worker.stop()

    def _header(self, d: Delivery):
        """The decoded message if it is a request for this node whose reply stream we may write."""
        try:
            msg = decode(d.fields.get(b"b"), self.max_bytes)
        except CodecError as exc:
            raise PermanentError(f"undecodable bundle: {exc}") from None
        h = msg.header
        if h.kind != "request":
            raise PermanentError(f"h.kind: expected request, got {h.kind!r}")
        if h.network != self.network or h.node != self.node:
            raise PermanentError(f"h.network/h.node: bundle for {h.network}/{h.node} reached {self.network}/{self.node}")
        if not h.reply_to.startswith(self.keys.replies):
            raise PermanentError(f"h.reply_to: {h.reply_to!r} is not a reply stream of this session")
        return h, msg

    def _request(self, d: Delivery):
        h, msg = self._header(d)
        blob = msg.meta.get("blob")
        try:
            if blob is None:
                arrays = request_arrays(msg, needs=())
            elif not (isinstance(blob, str) and blob.startswith(self.keys.all_blobs) and len(blob) < 512):
                raise PermanentError(f"m.blob: {str(blob)[:80]!r} is not a blob of this session")
            else:
                arrays = blobs.CACHE.arrays(self.r, blob, self.max_bytes)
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
        t = time.perf_counter()
        set_trace(h.trace_id)  # nested calls this op makes carry the caller's trace id
        try:
            res = np.asarray(self.op.compute(bundle), dtype=np.float64)
        finally:
            set_trace(None)
        self.compute_seconds += time.perf_counter() - t
        self.requests += len(bundle)
        if res.shape != (len(bundle), 3):
            raise RuntimeError(f"op {self.node} returned shape {res.shape} for {len(bundle)} requests")
        meta = {"fill": self.worker.fill(), "worker": self.consumer, "preferred": self.preferred}
        reply = Header("result", self.network, self.node, h.bundle_id, attempt=d.delivered - 1, trace_id=h.trace_id)
        # float32 where exact: the op's boundary rounded it so (facade.py, LightOp.RESULT)
        return h.reply_to, encode(reply, {"radiance": reply_radiance(res)}, meta)

    def _on_dead(self, d: Delivery, reason: str) -> Reply:
        try:  # a bundle with bad contents but a trustworthy header still gets its error reply
            h, _ = self._header(d)
        except PermanentError:
            return None  # nobody we can trust to tell
        err = Header("error", self.network, self.node, h.bundle_id, attempt=d.delivered - 1, trace_id=h.trace_id)
        return h.reply_to, encode(err, None, {"reason": reason, "worker": self.consumer})
