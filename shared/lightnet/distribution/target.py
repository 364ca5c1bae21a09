"""Destinations for bundles: a replica's stream over Redis.

A target keeps its own window (at most ``window`` bundles in flight) and what it knows of its
load: the queue fill level the host piggybacks on every reply, or, when that is stale, the
stream's length (acknowledged entries are deleted, so XLEN is the replica's backlog).
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future
from contextlib import suppress
from typing import Callable

import redis

from ..lighting.bundle import RequestBundle
from .channel import Channel

FRESH = 0.5   # seconds a piggybacked fill level stays trusted


class StreamTarget:
    """One work stream (a replica, a shared group, a mux service) reached through a channel."""

    def __init__(self, channel: Channel, stream: str, node: str, window: int = 3, preferred: int = 8192,
                 alive: Callable[[], bool] | None = None, share: bool = False,
                 reads=RequestBundle.FIELDS, fields=None):
        self.channel = channel
        self.stream = stream
        self.node = node
        self.window = window
        self.preferred = preferred
        self._alive = alive
        self.share = share   # bundles also asked of other nodes: send them as blobs (blobs.py)
        # The compact wire: ``reads`` the fields the node needs (always sent), ``fields`` those
        # sent when the bundle carries them: a blob shared with other nodes carries the union of
        # what they read, so each of them names the same arrays and it is stored once.
        self.reads = frozenset(reads)
        self.fields = self.reads if fields is None else frozenset(fields) | self.reads
        self._slots = threading.Semaphore(window)
        self.inflight = 0
        self.sent = 0
        self._fill = 0.0
        self._fill_t = -1e9
        self._xlen_t = -1e9
        self._lock = threading.Lock()

    def submit(self, bundle: RequestBundle) -> Future:
        self._slots.acquire()
        with self._lock:
            self.inflight += 1
            self.sent += 1
        arrays = bundle.arrays(self.reads | self.fields.intersection(bundle.present))
        fut = self.channel.send(self.stream, self.node, arrays, len(bundle), share=self.share)
        fut.add_done_callback(self._done)
        return fut

    def _done(self, fut: Future) -> None:
        meta = getattr(fut, "meta", None) or {}
        with self._lock:
            self.inflight -= 1
            if "fill" in meta:
                self._fill, self._fill_t = float(meta["fill"]), time.monotonic()
            if isinstance(meta.get("preferred"), int) and meta["preferred"] > 0:
                self.preferred = meta["preferred"]
        self._slots.release()

    def depth(self) -> float:
        """Bundles queued at the replica: piggybacked fill level, else XLEN of its stream."""
        now = time.monotonic()
        if now - self._fill_t > FRESH and now - self._xlen_t > 0.2:
            self._xlen_t = now
            with suppress(redis.RedisError):
                self._fill, self._fill_t = float(self.channel.r.xlen(self.stream)), now
        return self._fill

    def alive(self) -> bool:
        return True if self._alive is None else self._alive()

