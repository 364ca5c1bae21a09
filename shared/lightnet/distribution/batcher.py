"""Request bundling with asynchronous request-callback (the client side of the paper's protocol).

Facade calls from any number of threads are cut into pieces of at most ``max_requests`` rows and
packed into bundles: a bundle leaves when it is full or its oldest piece has waited ``max_wait``.
Up to ``window`` bundles are in flight at once; each reply completes its pieces by callback, and a
caller blocks only on its own pieces. A bounded queue gives backpressure instead of growth.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from concurrent.futures import Future
from typing import Callable, NamedTuple

import numpy as np

from ..errors import ClusterError
from ..lighting.bundle import RequestBundle

Dispatch = Callable[[RequestBundle], Future]


class _Call:
    __slots__ = ("out", "left", "event", "error", "lock")

    def __init__(self, n: int, pieces: int):
        self.out = np.empty((n, 3))
        self.left = pieces
        self.event = threading.Event()
        self.error: BaseException | None = None
        self.lock = threading.Lock()

    def piece_done(self, error: BaseException | None = None) -> None:
        with self.lock:
            if error is not None and self.error is None:
                self.error = error
            self.left -= 1
            if self.left <= 0 or error is not None:
                self.event.set()


class _Piece(NamedTuple):
    """Rows ``lo:hi`` of one caller's requests, waiting for a bundle since ``queued_at``."""

    requests: RequestBundle
    lo: int
    hi: int
    call: _Call
    queued_at: float

    @property
    def rows(self) -> int:
        return self.hi - self.lo

    def bundle(self) -> RequestBundle:
        return self.requests.subset(slice(self.lo, self.hi))


class Batcher:
    """Packs ``compute`` calls into bundles handed to ``dispatch`` (which returns a future)."""

    def __init__(self, dispatch: Dispatch, max_requests: int = 1024, max_wait: float = 0.002,
                 window: int = 3, max_queued: int | None = None, name: str = "batcher"):
        if max_requests < 1 or window < 1:
            raise ValueError("max_requests and window must be >= 1")
        self.dispatch = dispatch
        self.max_requests = max_requests
        self.max_wait = max_wait
        self.window = window
        self.max_queued = max_queued or max(64 * max_requests, 1 << 16)
        self._queue: deque[_Piece] = deque()
        self._queued = 0
        self.waiting_for_room = 0      # callers blocked by backpressure right now (tests, stats)
        self._cv = threading.Condition()
        self._slots = threading.Semaphore(window)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"send-{name}", daemon=True)
        self._thread.start()

    def compute(self, requests: RequestBundle) -> np.ndarray:
        n = len(requests)
        if n == 0:
            return np.zeros((0, 3))
        bounds = list(range(0, n, self.max_requests)) + [n]
        call = _Call(n, len(bounds) - 1)
        now = time.monotonic()
        with self._cv:
            while self._queued >= self.max_queued and not self._closed:
                self.waiting_for_room += 1
                try:
                    self._cv.wait(0.5)
                finally:
                    self.waiting_for_room -= 1
            if self._closed:
                raise ClusterError("remote node closed")
            for lo, hi in zip(bounds[:-1], bounds[1:]):
                self._queue.append(_Piece(requests, lo, hi, call, now))
            self._queued += n
            self._cv.notify_all()
        while not call.event.wait(0.5):
            if self._closed:
                raise ClusterError("remote node closed while waiting for results")
        if call.error is not None:
            raise call.error
        return call.out

    def close(self) -> None:
        with self._cv:
            self._closed = True
            pending = list(self._queue)
            self._queue.clear()
            self._cv.notify_all()
        self._slots.release()  # wake the sender if it waits for a slot
        for piece in pending:
            piece.call.piece_done(ClusterError("remote node closed"))

    def _take(self) -> list[_Piece] | None:
        with self._cv:
            while not self._queue and not self._closed:
                self._cv.wait()
            if self._closed:
                return None
            deadline = self._queue[0].queued_at + self.max_wait
            while self._queued < self.max_requests and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
            take, rows = [], 0
            while self._queue and rows + self._queue[0].rows <= self.max_requests:
                piece = self._queue.popleft()
                take.append(piece)
                rows += piece.rows
            self._queued -= rows
            self._cv.notify_all()
            return take

    def _run(self) -> None:
        while True:
            # A slot first, then gather: while all slots are busy, pieces pile up into fuller bundles.
            self._slots.acquire()
            take = self._take()
            if take is None:
                return
            if len(take) == 1:   # one piece: a view of the caller's rows (no copy; blobs.py knows it again)
                piece = take[0]
                bundle = piece.requests if piece.rows == len(piece.requests) else piece.bundle()
            else:
                bundle = RequestBundle.concat([piece.bundle() for piece in take])
            try:
                fut = self.dispatch(bundle)
            except Exception as exc:  # a dispatch that cannot even start fails only these calls
                self._slots.release()
                for piece in take:
                    piece.call.piece_done(exc)
                continue
            fut.add_done_callback(lambda f, take=take: self._done(take, f))

    def _done(self, take: list[_Piece], fut: Future) -> None:
        self._slots.release()
        exc = fut.exception()
        if exc is None:
            res = fut.result()
            rows = sum(piece.rows for piece in take)
            if getattr(res, "shape", None) != (rows, 3):
                exc = ClusterError(f"reply has shape {getattr(res, 'shape', None)}, expected ({rows}, 3)")
        off = 0
        for piece in take:
            if exc is None:
                piece.call.out[piece.lo:piece.hi] = res[off:off + piece.rows]
                off += piece.rows
            piece.call.piece_done(exc)
