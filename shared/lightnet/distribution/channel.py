"""A caller's reply stream: send bundles to work streams and get futures back.

One channel per process and session; all proxies in the process share it. Its listener thread
reads the reply stream and completes futures by bundle id. A reply whose bundle is no longer
pending (a reclaimed bundle redone by a second worker) is a duplicate and is dropped.

On a Redis Cluster a master's failover may lose writes it had acknowledged (replication is
asynchronous): a request, a blob, or a reply. So there the channel keeps what it sent until the reply
comes, watches the cluster's epoch (every failover raises it), and after a failover sends every
unanswered bundle again (blob first); a worker that had it already answers twice, and the second reply
is dropped as above. Results are pure functions of the request, so the image is the same.
"""

from __future__ import annotations

import itertools
import logging
import os
import secrets
import socket
import threading
import time
import uuid
from concurrent.futures import Future
from contextlib import suppress
from dataclasses import dataclass

import numpy as np
import redis

from ..errors import ClusterError, CodecError
from .blobs import SentBlobs
from .codec import Header, decode, encode, wire_request_arrays
from .keys import SessionKeys
from .link import Backoff, RedisErrors, cluster_epoch, ensure_group, is_cluster

log = logging.getLogger(__name__)

_trace = threading.local()


def set_trace(trace_id: str | None) -> None:
    """Bundles sent from this thread carry ``trace_id`` (a host sets it while serving a bundle)."""
    _trace.id = trace_id


@dataclass
class ChannelStats:
    """Counters for benchmarks and tests: what one caller moved."""

    bundles: int = 0
    requests: int = 0
    bytes_out: int = 0
    duplicates: int = 0   # replies to bundles no longer pending (a redone bundle's second reply)


class Channel:
    """Sends request bundles and routes their replies (results or errors) to futures."""

    def __init__(self, r: redis.Redis, keys: SessionKeys, network: str, caller: str | None = None,
                 reply_timeout: float = 600.0, max_bytes: int = 64 << 20):
        self.r = r
        self.keys = keys
        self.network = network
        self.caller = caller or f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.reply_stream = keys.reply(self.caller)
        self.cluster = is_cluster(r)
        # cluster only: what each unanswered bundle sent (stream, payload, blob), the stored blobs'
        # bytes, and the epoch last seen, to send them again after a failover (module docstring)
        self._sent: dict[str, tuple[str, bytes, str | None]] = {}
        self._blob_bytes: dict[str, bytes] = {}
        self._epoch = cluster_epoch(r)
        self.resent = 0
        # Workers reply with NOMKSTREAM (a late reply must not recreate a deleted stream), so the
        # stream exists from the start: an empty stream with an unused group.
        ensure_group(r, self.reply_stream, "caller")
        self.reply_timeout = reply_timeout
        self.max_bytes = max_bytes
        self.stats = ChannelStats()
        self.blobs = SentBlobs(keys.blobs(self.caller), network)
        self._ids = itertools.count()
        self._pending: dict[str, tuple[Future, float, str]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._error: Exception | None = None
        self._thread = threading.Thread(target=self._listen, name=f"replies-{self.caller}", daemon=True)
        self._thread.start()

    def send(self, stream: str, node: str, arrays: dict[str, np.ndarray], rows: int, share: bool = False) -> Future:
        """Queue one bundle on ``stream``; the future yields the result arrays' ``radiance``.

        ``share``: the same bundle is likely asked of other nodes too; it is stored once as a blob
        and the request names it (blobs.py). Request fields travel in their wire dtypes
        (``RequestBundle.WIRE``: float32 points and directions)."""
        fut: Future = Future()
        if self._error is not None:
            fut.set_exception(self._error)
            return fut
        # Unpredictable: a reply forged in advance for a guessed id would complete the future.
        bid = f"{self.caller}:{next(self._ids)}-{secrets.token_hex(8)}"
        header = Header("request", self.network, node, bid, reply_to=self.reply_stream,
                        trace_id=getattr(_trace, "id", None) or bid)
        blob = blob_payload = None
        deletes: list[str] = []
        if share:
            blob, blob_payload, deletes = self.blobs.use(arrays)
            payload = encode(header, None, {"blob": blob})
        else:
            payload = encode(header, wire_request_arrays(arrays))
            deletes = self.blobs.pending_deletes() if self.blobs.stored else []
        with self._lock:
            self._pending[bid] = (fut, time.monotonic(), node)
            if self.cluster:
                self._sent[bid] = (stream, payload, blob)
                if blob_payload is not None:
                    self._blob_bytes[blob] = blob_payload
                for k in deletes:
                    self._blob_bytes.pop(k, None)
            self.stats.bundles += 1
            self.stats.requests += rows
            self.stats.bytes_out += len(payload) + (len(blob_payload) if blob_payload else 0)
        if blob is not None:
            fut.add_done_callback(lambda _f, blob=blob: self.blobs.release(blob))
        try:
            if blob_payload is None and not deletes:
                self.r.xadd(stream, {b"b": payload})
            elif self.cluster:
                # The blob and the work stream sit in different slots (so masters): a cluster pipeline
                # would send to both at once, and a worker could read the request before the blob is
                # stored. Blob first, then the request.
                if blob_payload is not None:
                    self.r.set(blob, blob_payload, px=int(self.reply_timeout * 1000) + 60000)
                if deletes:
                    self.r.unlink(*deletes)   # one caller's blobs share a slot (keys.py)
                self.r.xadd(stream, {b"b": payload})
            else:   # one round trip: store the blob (and drop unneeded ones) before the request naming it
                p = self.r.pipeline(transaction=False)
                if blob_payload is not None:
                    p.set(blob, blob_payload, px=int(self.reply_timeout * 1000) + 60000)
                if deletes:
                    p.unlink(*deletes)
                p.xadd(stream, {b"b": payload})
                p.execute()
        except RedisErrors + (OSError,) as exc:
            with self._lock:
                self._pending.pop(bid, None)
                self._sent.pop(bid, None)
            fut.set_exception(ClusterError(f"node {node}: cannot send bundle to Redis ({exc})"))
        return fut

    def fail_all(self, exc: Exception) -> None:
        """Fail every pending and future send (the session is lost); waiters wake with ``exc``."""
        self._error = exc
        with self._lock:
            pending, self._pending = self._pending, {}
            self._sent.clear()
        for fut, _, _ in pending.values():
            if not fut.done():
                fut.set_exception(exc)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        self.fail_all(ClusterError("channel closed"))
        with suppress(*RedisErrors):
            self.r.delete(self.reply_stream, *self.blobs.all_keys())

    def _listen(self) -> None:
        last = b"0-0"
        backoff = Backoff()
        last_trim = last_check = time.monotonic()
        untrimmed = False
        while not self._stop.is_set():
            try:
                # Long blocks: an idle caller wakes once a second (idle polling is CPU every frame pays).
                resp = self.r.xread({self.reply_stream: last}, count=256, block=1000)
                backoff.reset()
            except RedisErrors:   # connection errors too (a cluster with no node reachable): ride them out
                backoff.sleep(self._stop)
                continue
            for _, entries in resp or ():
                for eid, fields in entries:
                    last = eid
                    untrimmed = True
                    try:
                        self._complete(fields.get(b"b"))
                    except Exception:  # noqa: BLE001 - one bad reply must not stop every caller's replies
                        log.exception("reply %s on %s could not be completed", eid, self.reply_stream)
            now = time.monotonic()
            if untrimmed and now - last_trim > 0.5:
                last_trim, untrimmed = now, False
                # drop replies already read, so the reply stream stays short
                with suppress(*RedisErrors):
                    self.r.xtrim(self.reply_stream, minid=last, approximate=False)
            if now - last_check > 1.0:
                last_check = now
                self._expire(now)
                if self.cluster:
                    self._after_failover()

    def _after_failover(self) -> None:
        """Send every unanswered bundle again if the cluster failed over since the last look."""
        epoch = cluster_epoch(self.r)
        if epoch is None or epoch == self._epoch:
            return
        before, self._epoch = self._epoch, epoch
        with self._lock:
            again = list(self._sent.values())
            blobs = {b: self._blob_bytes.get(b) for _, _, b in again if b is not None}
        if before is None or not again:
            return
        log.warning("Redis Cluster failover (epoch %s -> %s): sending %d unanswered bundles of %s again, "
                    "in case Redis lost them", before, epoch, len(again), self.reply_stream)
        try:
            for key, raw in blobs.items():
                if raw is not None:
                    self.r.set(key, raw, px=int(self.reply_timeout * 1000) + 60000)
            for stream, payload, _ in again:
                self.r.xadd(stream, {b"b": payload})
            self.resent += len(again)
        except RedisErrors + (OSError,) as exc:
            self._epoch = before   # try again on the next look
            log.warning("sending again after the failover failed (%s); retrying", exc)

    def _complete(self, raw) -> None:
        try:
            msg = decode(raw, self.max_bytes)
        except CodecError:
            return  # a reply we cannot read names no bundle we could complete
        with self._lock:
            item = self._pending.pop(msg.header.bundle_id, None)
            self._sent.pop(msg.header.bundle_id, None)
            if item is None:
                self.stats.duplicates += 1
                return
        fut = item[0]
        fut.meta = msg.meta
        if msg.header.kind == "result" and msg.meta.get("arrays") == "all":
            fut.set_result(msg.arrays)   # every array: a photon map shard's search state (shard_router.py)
        elif msg.header.kind == "result" and "radiance" in msg.arrays:
            fut.set_result(msg.arrays["radiance"])
        else:
            reason = msg.meta.get("reason", "no reason given")
            fut.set_exception(ClusterError(f"node {msg.header.node}: bundle {msg.header.bundle_id} failed "
                                           f"on worker {msg.meta.get('worker', '?')}: {reason}"))

    def _expire(self, now: float) -> None:
        with self._lock:
            late = [b for b, (_, t, _) in self._pending.items() if now - t > self.reply_timeout]
            items = [(b, self._pending.pop(b)) for b in late]
            for b in late:
                self._sent.pop(b, None)
        for bid, (fut, _, node) in items:
            fut.set_exception(ClusterError(f"node {node}: no reply to bundle {bid} within {self.reply_timeout:.0f}s "
                                           f"(are workers for {node!r} running?)"))
