"""Bounded image building for the image routes: at most one build per job at a time (a second
request for the same picture waits for the first and gets its bytes), at most ``parallel`` builds
in the process at once, and the results kept in a small cache (bounded in bytes) keyed by what
they show: the job, its finished tile count (a partial image is rebuilt only when a tile came),
the layer, the exposure and the size. A viewer polling a 4096 x 4096 job per tab costs one build
per new tile, not one per request."""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable, Hashable


class ImageBuilds:
    """Single-flight, bounded, cached builds of image bytes."""

    def __init__(self, max_bytes: int = 128 << 20, parallel: int = 2):
        self.max_bytes = max_bytes
        self._cache: OrderedDict[Hashable, bytes] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()
        self._job_locks: dict[str, threading.Lock] = {}
        self._slots = threading.BoundedSemaphore(parallel)
        self.builds = 0   # how many builds ran (tests, metrics)

    def _job_lock(self, job: str) -> threading.Lock:
        with self._lock:
            lock = self._job_locks.get(job)
            if lock is None:
                if len(self._job_locks) > 1024:   # forget the locks nobody holds
                    self._job_locks = {j: lk for j, lk in self._job_locks.items() if lk.locked()}
                lock = self._job_locks[job] = threading.Lock()
            return lock

    def _cached(self, key: Hashable) -> bytes | None:
        with self._lock:
            data = self._cache.get(key)
            if data is not None:
                self._cache.move_to_end(key)
            return data

    def get(self, job: str, key: tuple, build: Callable[[], bytes]) -> bytes:
        """The bytes for ``(job, *key)``: from the cache, or built once (one build per job at a time)."""
        full = (job, *key)
        data = self._cached(full)
        if data is not None:
            return data
        with self._job_lock(job):
            data = self._cached(full)
            if data is not None:
                return data
            with self._slots:
                data = build()
                self.builds += 1
            self._keep(full, data)
            return data

    def _keep(self, key: tuple, data: bytes) -> None:
        if len(data) > self.max_bytes // 4:
            return   # one picture must not push everything else out
        with self._lock:
            # an older picture of the same job and view (fewer tiles) is of no more use
            for k in [k for k in self._cache if k[0] == key[0] and k[2:] == key[2:] and k != key]:
                self._size -= len(self._cache.pop(k))
            self._cache[key] = data
            self._size += len(data)
            while self._size > self.max_bytes and self._cache:
                _, old = self._cache.popitem(last=False)
                self._size -= len(old)
