"""CPU seconds of a piece of work, counted on the thread that asked for it (the cost model's clock).

``time.thread_time`` counts only the calling thread; work an op hands to a pool of its own
(``ThreadSplit``, the photon map's shooting, the irradiance cache's records) would be lost. A pool
submission wrapped in ``counted(fn)`` charges the CPU seconds its task spent (on the pool's
thread, including what that task charged in turn) to the thread that wrapped it, so
``thread_cpu()`` on the asking thread covers the whole piece of work. Only the standard library:
this sits below every layer (lighting imports it). Counting changes no result.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, TypeVar

T = TypeVar("T")
_local = threading.local()


class _Charged:
    """CPU seconds charged to one thread by the pool tasks it started (added from other threads)."""

    __slots__ = ("seconds", "lock")

    def __init__(self) -> None:
        self.seconds = 0.0
        self.lock = threading.Lock()

    def add(self, s: float) -> None:
        with self.lock:
            self.seconds += s


def _charged() -> _Charged:
    c = getattr(_local, "charged", None)
    if c is None:
        c = _local.charged = _Charged()
    return c


def thread_cpu() -> float:
    """This thread's CPU seconds so far plus those its ``counted`` pool tasks spent (monotonic)."""
    return time.thread_time() + _charged().seconds


def counted(fn: Callable[..., T]) -> Callable[..., T]:
    """``fn`` as a pool task whose CPU seconds are charged to the thread calling ``counted``."""
    to = _charged()

    def run(*args, **kw) -> T:
        t = thread_cpu()
        try:
            return fn(*args, **kw)
        finally:
            to.add(thread_cpu() - t)
    return run
