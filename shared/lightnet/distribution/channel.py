"""A caller's reply stream: send bundles to work streams and get futures back.

One channel per process and session; all proxies in the process share it. Its listener thread
reads the reply stream and completes futures by bundle id. A reply whose bundle is no longer
pending (a reclaimed bundle redone by a second worker) is a duplicate and is dropped.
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
from ..lighting.bundle import RequestBundle
from .blobs import SentBlobs
from .codec import Header, decode, encode
from .keys import SessionKeys
from .link import Backoff, ensure_group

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
            payload = encode(header, RequestBundle.wire_arrays(arrays))
            deletes = self.blobs.pending_deletes() if self.blobs.stored else []
        with self._lock:
            self._pending[bid] = (fut, time.monotonic(), node)
            self.stats.bundles += 1
            self.stats.requests += rows
            self.stats.bytes_out += len(payload) + (len(blob_payload) if blob_payload else 0)
        if blob is not None:
            fut.add_done_callback(lambda _f, blob=blob: self.blobs.release(blob))
        try:
            if blob_payload is None and not deletes:
                self.r.xadd(stream, {b"b": payload})
            else:   # one round trip: store the blob (and drop unneeded ones) before the request naming it
                p = self.r.pipeline(transaction=False)
                if blob_payload is not None:
                    p.set(blob, blob_payload, px=int(self.reply_timeout * 1000) + 60000)
                if deletes:
                    p.unlink(*deletes)
                p.xadd(stream, {b"b": payload})
                p.execute()
        except (redis.RedisError, OSError) as exc:
            with self._lock:
                self._pending.pop(bid, None)
            fut.set_exception(ClusterError(f"node {node}: cannot send bundle to Redis ({exc})"))
        return fut

    def fail_all(self, exc: Exception) -> None:
        """Fail every pending and future send (the session is lost); waiters wake with ``exc``."""
        self._error = exc
        with self._lock:
            pending, self._pending = self._pending, {}
        for fut, _, _ in pending.values():
            if not fut.done():
                fut.set_exception(exc)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        self.fail_all(ClusterError("channel closed"))
        with suppress(redis.RedisError):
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
            except redis.RedisError:   # connection errors too: ride them out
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
                with suppress(redis.RedisError):
                    self.r.xtrim(self.reply_stream, minid=last, approximate=False)
            if now - last_check > 1.0:
                last_check = now
                self._expire(now)

    def _complete(self, raw) -> None:
        try:
            msg = decode(raw, self.max_bytes)
        except CodecError:
            return  # a reply we cannot read names no bundle we could complete
        with self._lock:
            item = self._pending.pop(msg.header.bundle_id, None)
            if item is None:
                self.stats.duplicates += 1
                return
        fut = item[0]
        fut.meta = msg.meta
        if msg.header.kind == "result" and "radiance" in msg.arrays:
            fut.set_result(msg.arrays["radiance"])
        else:
            reason = msg.meta.get("reason", "no reason given")
            fut.set_exception(ClusterError(f"node {msg.header.node}: bundle {msg.header.bundle_id} failed "
                                           f"on worker {msg.meta.get('worker', '?')}: {reason}"))

    def _expire(self, now: float) -> None:
        with self._lock:
            late = [b for b, (_, t, _) in self._pending.items() if now - t > self.reply_timeout]
            items = [(b, self._pending.pop(b)) for b in late]
        for bid, (fut, _, node) in items:
            fut.set_exception(ClusterError(f"node {node}: no reply to bundle {bid} within {self.reply_timeout:.0f}s "
                                           f"(are workers for {node!r} running?)"))
