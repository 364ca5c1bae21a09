"""Facade wrappers used by the in-process network: memoizing for AOVs, splitting over threads."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..cpuclock import counted
from ..lighting.bundle import RequestBundle
from ..lighting.facade import LightOp


class Wrapper(LightOp):
    """A facade around another facade; setup and lifecycle calls go to the wrapped op."""

    BOUNDARY = False   # the wrapped op is the node boundary (facade.py)

    def __init__(self, inner: LightOp):
        self.inner = inner
        self.name = inner.name

    @property
    def reads(self) -> frozenset[str]:
        return self.inner.reads

    def setup(self) -> None:
        self.inner.setup()

    def setup_tasks(self) -> int:
        return self.inner.setup_tasks()

    def run_setup_task(self, index: int) -> dict[str, np.ndarray]:
        return self.inner.run_setup_task(index)

    def finish_setup(self, results: list[dict[str, np.ndarray]]) -> None:
        self.inner.finish_setup(results)

    def compute(self, requests: RequestBundle) -> np.ndarray:
        return self.inner.compute(requests)

    def close(self) -> None:
        self.inner.close()


class Memo(Wrapper):
    """Remembers, per thread, the result for the bundle object last asked, so an AOV pass that asks
    every node for the same camera bundle computes each node once."""

    def __init__(self, inner: LightOp):
        super().__init__(inner)
        self._local = threading.local()

    def compute(self, requests: RequestBundle) -> np.ndarray:
        cache = getattr(self._local, "cache", None)
        rows = requests.origin   # a combine's inputs get its requests as a new object of the same rows
        if cache is not None and cache[0] is rows:
            return cache[1]
        out = self.inner.compute(requests)
        self._local.cache = (rows, out)
        return out

    def forget(self) -> None:
        self._local.cache = None


class ThreadSplit(Wrapper):
    """Runs the wrapped op on N slices of each bundle in parallel threads (placement ``threads: N``)."""

    MIN_SLICE = 256   # rows per slice at the least

    def __init__(self, inner: LightOp, threads: int):
        super().__init__(inner)
        self.threads = threads
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix=f"op-{inner.name}")

    def compute(self, requests: RequestBundle) -> np.ndarray:
        n = len(requests)
        parts = min(self.threads, max(1, n // self.MIN_SLICE))
        if parts <= 1:
            return self.inner.compute(requests)
        bounds = np.linspace(0, n, parts + 1).astype(int)
        task = counted(self.inner.compute)   # its CPU seconds charged to this thread (cpuclock.py)
        futs = [self._pool.submit(task, requests.subset(slice(a, b)))
                for a, b in zip(bounds[:-1], bounds[1:])]
        return np.concatenate([f.result() for f in futs])

    def close(self) -> None:
        self._pool.shutdown(wait=False)
        self.inner.close()
