"""Overlap of local work and remote lighting: more tile threads than CPU tokens.

A renderer given N threads runs more tiles than that at once, but a tile thread computes only
while it holds one of N tokens; it gives its token back while it waits for remote results (the
proxies' ``compute``), so another tile traces its camera rays meanwhile. With one token the renderer
never computes on more than one thread, yet its camera rays and the remote lighting overlap.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager


class Gate:
    """``tokens`` CPU tokens; ``hold()`` around local work, ``waiting()`` around a remote wait."""

    def __init__(self, tokens: int):
        if tokens < 1:
            raise ValueError("a gate needs at least one token")
        self._sem = threading.Semaphore(tokens)
        self._held = threading.local()

    @contextmanager
    def hold(self):
        self._sem.acquire()
        self._held.on = True
        try:
            yield
        finally:
            self._held.on = False
            self._sem.release()

    @contextmanager
    def waiting(self):
        """Give this thread's token back for the duration (no-op for a thread that holds none:
        setup threads, nested calls on a worker)."""
        if not getattr(self._held, "on", False):
            yield
            return
        self._held.on = False
        self._sem.release()
        try:
            yield
        finally:
            self._sem.acquire()
            self._held.on = True
