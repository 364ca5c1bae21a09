"""One request bundle asked of several remote nodes travels once.

A ``combine`` asks each of its inputs with the same bundle (gi's ``total``: direct, caustics and
indirect), one after the other. Sent inline, the same 700 kB cross Redis three times each way. For
proxies whose bundles are shared like that (placement decides), the caller stores the bundle's
arrays once under a blob key (``SET ... PX``) and sends requests that name it; a worker fetches a
blob once and keeps it in a small per-process cache for its other hosts.

Client side, a piece is recognised by the buffers of its arrays (address and size; the entry holds
the arrays, so the memory cannot be reused while it is cached) and then compared byte for byte
with what the blob holds, so an array changed in place is sent anew, never answered from stale
data. A blob lives while a request naming it is unanswered; it is deleted once it has fallen out
of the cache and no request needs it any more, and it expires after ``ttl_ms`` in any case (a
caller that died). At most ``capacity`` blobs per caller exist at once.
"""

from __future__ import annotations

import itertools
import threading
from collections import OrderedDict

import numpy as np
import redis

from ..errors import BlobMissing, CodecError  # noqa: F401 - BlobMissing lives in errors.py
from .codec import Header, decode, encode, request_arrays, wire_request_arrays
from .link import is_cluster


class _Sent:
    __slots__ = ("key", "arrays", "snapshot", "refs", "evicted")

    def __init__(self, key: str, arrays: dict, snapshot: dict):
        self.key, self.arrays, self.snapshot, self.refs, self.evicted = key, arrays, snapshot, 0, False


def _identity(arrays: dict[str, np.ndarray]) -> tuple:
    return tuple((name, a.__array_interface__["data"][0], a.nbytes, a.dtype.str, a.shape)
                 for name, a in arrays.items())


def _same(arrays: dict[str, np.ndarray], snapshot: dict[str, np.ndarray]) -> bool:
    return all(np.array_equal(np.ascontiguousarray(a).reshape(-1).view(np.uint8),
                              snapshot[name].reshape(-1).view(np.uint8)) for name, a in arrays.items())


class SentBlobs:
    """A caller's blobs: which bundles are stored, under which key, and who still needs them."""

    def __init__(self, prefix: str, network: str, capacity: int = 16):
        self.prefix = prefix          # the session's blob key prefix plus the caller, e.g. ln:s:blob:c:
        self.network = network
        self.capacity = capacity
        self._ids = itertools.count()
        self._lru: OrderedDict[tuple, _Sent] = OrderedDict()
        self._by_key: dict[str, _Sent] = {}
        self._deletes: list[str] = []
        self._lock = threading.Lock()
        self.stored = 0

    def use(self, arrays: dict[str, np.ndarray]) -> tuple[str, bytes | None, list[str]]:
        """(blob key, payload to store or None when already stored, blob keys to delete now)."""
        ident = _identity(arrays)
        with self._lock:
            e = self._lru.get(ident)
            if e is not None and _same(arrays, e.snapshot):
                e.refs += 1
                self._lru.move_to_end(ident)
                return e.key, None, self._take_deletes()
            if e is not None:           # same buffers, other contents: changed in place
                self._drop(ident)
            key = f"{self.prefix}{next(self._ids)}"
            payload = encode(Header("data", self.network, "blob", key), wire_request_arrays(arrays))
            # The caller's own bytes, not the wire's (float32): what the next use compares with.
            e = _Sent(key, arrays, {name: np.array(a) for name, a in arrays.items()})
            e.refs = 1
            self._lru[ident] = e
            self._by_key[key] = e
            while len(self._lru) > self.capacity:
                self._drop(next(iter(self._lru)))
            self.stored += 1
            return key, payload, self._take_deletes()

    def release(self, key: str) -> None:
        """A request naming ``key`` was answered (or failed)."""
        with self._lock:
            e = self._by_key.get(key)
            if e is None:
                return
            e.refs -= 1
            if e.refs <= 0 and e.evicted:
                del self._by_key[key]
                self._deletes.append(key)

    def pending_deletes(self) -> list[str]:
        with self._lock:
            return self._take_deletes()

    def all_keys(self) -> list[str]:
        with self._lock:
            return list(self._by_key) + self._take_deletes()

    def _drop(self, ident: tuple) -> None:
        e = self._lru.pop(ident)
        e.evicted, e.arrays = True, None
        if e.refs <= 0:
            self._by_key.pop(e.key, None)
            self._deletes.append(e.key)

    def _take_deletes(self) -> list[str]:
        out, self._deletes = self._deletes, []
        return out


class BlobCache:
    """A worker's recently fetched blobs, shared by every host in the process."""

    def __init__(self, capacity: int = 32):
        self.capacity = capacity
        self._lru: OrderedDict[str, dict] = OrderedDict()
        self._fetching: dict[str, threading.Event] = {}
        self._checked: dict[str, set] = {}   # per cached entry: who has checked it (gone with it)
        self._sizes: dict[str, tuple[int, int]] = {}   # per cached entry: (message bytes, array bytes)
        self._lock = threading.Lock()
        self.fetched = self.hits = 0

    def sizes(self, key: str) -> tuple[int, int]:
        """(whole message, arrays' data) bytes of the cached blob ``key`` as it came from Redis (the
        cost model's bytes in); (0, 0) once it left the cache."""
        with self._lock:
            return self._sizes.get(key, (0, 0))

    def is_checked(self, key: str, arrays: dict, checker: object) -> bool:
        """Whether ``checker`` has checked these very ``arrays`` (not an earlier fetch of ``key``,
        which Redis may have held different contents for)."""
        with self._lock:
            return self._lru.get(key) is arrays and id(checker) in self._checked.get(key, ())

    def mark_checked(self, key: str, arrays: dict, checker: object) -> None:
        with self._lock:
            if self._lru.get(key) is arrays:
                self._checked.setdefault(key, set()).add(id(checker))

    def arrays(self, r: redis.Redis, key: str, max_bytes: int) -> dict[str, np.ndarray]:
        """The request arrays stored under ``key`` (checked against the RequestBundle layout; the
        fields it carries, which its host checks against what its op reads)."""
        while True:
            with self._lock:
                got = self._lru.get(key)
                if got is not None:
                    self._lru.move_to_end(key)
                    self.hits += 1
                    return got
                busy = self._fetching.get(key)
                if busy is None:   # this thread fetches it; hosts asking meanwhile wait for it
                    busy = self._fetching[key] = threading.Event()
                    break
            busy.wait(30)
        try:
            raw = r.get(key)
            if raw is None:
                lost = "; a Redis Cluster failover may have lost it" if is_cluster(r) else ""
                raise BlobMissing(f"blob {key} is not stored (any more{lost})")
            msg = decode(raw, max_bytes)
            if msg.header.kind != "data" or msg.header.bundle_id != key:
                raise CodecError(f"blob {key}: holds {msg.header.kind} {msg.header.bundle_id!r}")
            arrays = request_arrays(msg, needs=())
            with self._lock:
                self._lru[key] = arrays
                self._checked.pop(key, None)   # a new fetch is unchecked, whatever came before
                self._sizes[key] = (len(raw), sum(a.nbytes for a in msg.arrays.values()))
                while len(self._lru) > self.capacity:
                    old = self._lru.popitem(last=False)[0]
                    self._checked.pop(old, None)
                    self._sizes.pop(old, None)
                self.fetched += 1
            return arrays
        finally:
            with self._lock:
                self._fetching.pop(key, None)
            busy.set()


CACHE = BlobCache()
