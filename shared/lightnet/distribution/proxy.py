"""The client half-wrapper (RemoteOp) and the multiplexer (Mux): LightOp facades for remote nodes.

Code that calls ``compute`` cannot tell them from the real operator. Both pack calls into bundles
with a Batcher; RemoteOp sends every bundle to one target, Mux picks a replica per bundle.
"""

from __future__ import annotations

import itertools
import threading
from concurrent.futures import Future

import numpy as np

from ..lighting.bundle import RequestBundle
from ..lighting.facade import LightOp
from .batcher import Batcher

STRATEGIES = ("least-depth", "round-robin", "shared")


class _Remote(LightOp):
    """Common facade plumbing: no scene, no params, setup happens where the node is hosted."""

    BOUNDARY = False   # the hosted op rounds; the wire carries the fields its targets send

    def __init__(self, name: str):
        self.name = name
        self.inputs = []
        self.params = {}
        self.scene = None

    def setup(self) -> None:
        """Nothing here: the hosts of the node did its setup before the network went live."""

    def setup_tasks(self) -> int:
        return 0

    gate = None   # an overlap.Gate: the calling thread gives its CPU token back while it waits

    def _targets(self) -> list:
        return []

    @property
    def reads(self) -> frozenset[str]:
        """What the remote node reads (its targets know: placement gives them the manifest's view)."""
        return frozenset().union(*(getattr(t, "reads", RequestBundle.FIELDS) for t in self._targets()))

    def compute(self, requests: RequestBundle) -> np.ndarray:
        # Refused here, in the caller's thread, naming the field, rather than in the sender's.
        for t in self._targets():
            requests.require(getattr(t, "reads", ()), f"node {self.name!r}")
        if self.gate is None:
            return self._batcher.compute(requests)
        with self.gate.waiting():
            return self._batcher.compute(requests)

    def close(self) -> None:
        self._batcher.close()


class RemoteOp(_Remote):
    """A node served by another process: bundles go to one target (a stream) ``window`` at a time."""

    def __init__(self, name: str, target, max_requests: int = 1024, max_wait: float = 0.002, window: int = 3):
        super().__init__(name)
        self.target = target
        self._batcher = Batcher(target.submit, max_requests, max_wait, window, name=name)

    def _targets(self) -> list:
        return [self.target]


class Mux(_Remote):
    """A facade in front of a pool of replicas; each bundle goes to one replica by ``strategy``.

    least-depth (default) picks the replica with the lowest queue depth (piggybacked fill level,
    XLEN as fallback); round-robin cycles; shared is a single target whose stream all replicas
    read in one consumer group (work stealing). A bundle larger than the chosen replica's
    preferred size is split, the parts routed separately and the results merged back in order.
    """

    def __init__(self, name: str, targets: list, strategy: str = "least-depth", max_requests: int = 1024,
                 max_wait: float = 0.002, window: int = 3):
        super().__init__(name)
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
        if not targets:
            raise ValueError("a mux needs at least one replica")
        self.targets = list(targets)
        self.strategy = strategy
        self._rr = itertools.count()
        self._lock = threading.Lock()
        self.splits = 0
        total = sum(getattr(t, "window", window) for t in self.targets)
        self._batcher = Batcher(self._route, max_requests, max_wait, total, name=name)

    def _targets(self) -> list:
        return self.targets

    def _choose(self):
        live = [t for t in self.targets if t.alive()] or self.targets
        if len(live) == 1:
            return live[0]
        if self.strategy == "round-robin":
            with self._lock:
                return live[next(self._rr) % len(live)]
        return min(live, key=lambda t: (t.inflight >= t.window, t.depth() + t.inflight, t.sent))

    def _route(self, bundle: RequestBundle) -> Future:
        first = self._choose()
        n, size = len(bundle), max(1, int(first.preferred))
        if n <= size:
            return first.submit(bundle)
        self.splits += 1
        parts = -(-n // size)
        bounds = np.linspace(0, n, parts + 1).astype(int)
        futs = [(first if i == 0 else self._choose()).submit(bundle.subset(slice(a, b)))
                for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))]
        return _merge(futs)

    def close(self) -> None:
        super().close()
        for t in self.targets:
            if hasattr(t, "close"):
                t.close()


def _merge(futs: list[Future]) -> Future:
    """One future for the concatenated results of ``futs``, in order."""
    out: Future = Future()
    left = [len(futs)]
    lock = threading.Lock()

    def done(_f):
        with lock:
            left[0] -= 1
            last = left[0] == 0
        if not last:
            return
        for f in futs:
            if f.exception() is not None:
                out.set_exception(f.exception())
                return
        out.set_result(np.concatenate([f.result() for f in futs]))
    for f in futs:
        f.add_done_callback(done)
    return out
