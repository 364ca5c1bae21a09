"""Batcher and Mux without Redis: packing, the window of W bundles, routing, re-packeting."""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest

from lightnet.distribution.batcher import Batcher
from lightnet.distribution.proxy import Mux
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import LightOp, NodeContext
from lightnet.cluster.local import wait_until
from helpers.oracles import LocalTarget


def bundle(n: int, start: int = 0) -> RequestBundle:
    sid = np.arange(start, start + n, dtype=np.uint64)
    p = np.stack([sid.astype(float), sid * 2.0, sid * 3.0], axis=1)
    return RequestBundle(p, p, p, np.zeros(n, np.int32), sid)


class Echo(LightOp):
    """Radiance = f(sample_id): any mix-up of rows shows."""

    def __init__(self, name="echo", delay=0.0):
        super().__init__(None, {}, [], NodeContext(name))
        self.delay = delay
        self.calls = 0
        self.sizes = []

    def compute(self, requests):
        self.calls += 1
        self.sizes.append(len(requests))
        if self.delay:
            time.sleep(self.delay)
        s = requests.sample_id.astype(float)
        return np.stack([s, s + 0.5, -s], axis=1)


def expected(b: RequestBundle) -> np.ndarray:
    s = b.sample_id.astype(float)
    return np.stack([s, s + 0.5, -s], axis=1)


def test_batcher_splits_packs_and_keeps_order():
    op = Echo()
    inflight, peak = [0], [0]
    lock = threading.Lock()
    pool = ThreadPoolExecutor(8)

    def dispatch(b):
        with lock:
            inflight[0] += 1
            peak[0] = max(peak[0], inflight[0])

        def run():
            time.sleep(0.002)
            out = op.compute(b)
            with lock:
                inflight[0] -= 1
            return out
        return pool.submit(run)

    bt = Batcher(dispatch, max_requests=100, max_wait=0.005, window=3)
    calls = [bundle(n, 1000 * i) for i, n in enumerate([1, 7, 250, 99, 100, 3, 0, 512])]
    with ThreadPoolExecutor(8) as callers:
        results = list(callers.map(bt.compute, calls))
    for b, res in zip(calls, results):
        assert np.array_equal(res, expected(b))
    assert max(op.sizes) <= 100
    assert peak[0] <= 3
    assert op.calls < sum(-(-len(b) // 100) for b in calls) + 4   # small calls shared bundles
    bt.close()


def test_batcher_error_reaches_only_its_callers():
    def dispatch(b):
        f = Future()
        if (b.sample_id == 13).any():
            f.set_exception(RuntimeError("boom"))
        else:
            f.set_result(expected(b))
        return f
    bt = Batcher(dispatch, max_requests=10, max_wait=0.0, window=2)
    with pytest.raises(RuntimeError, match="boom"):
        bt.compute(bundle(20))
    assert np.array_equal(bt.compute(bundle(5, 100)), expected(bundle(5, 100)))
    bt.close()


class ReportedDepth(LocalTarget):
    """A local replica whose queue depth is what the test says it is: the depth a remote replica
    reports (piggybacked fill level or XLEN), driven directly so no timing decides the route."""

    def __init__(self, op, depth: float = 0.0, window: int = 3):
        super().__init__(op, window=window)
        self.reported = depth

    def depth(self) -> float:
        return self.reported


def _route_one_at_a_time(mux, n: int, start: int) -> None:
    for i in range(n):  # one bundle per call: each is routed with the previous one answered
        b = bundle(10, start + 10 * i)
        assert np.array_equal(mux.compute(b), expected(b))


@pytest.mark.parametrize("deep_first", [True, False], ids=["deep-replica-first", "deep-replica-second"])
def test_mux_least_depth_routes_to_the_shallow_queue(deep_first):
    """Every bundle goes to the replica reporting the shorter queue, whichever position it has;
    when the depths swap, so does the route. "Always replica 0", "first live replica" and
    round-robin each send some bundles to the deep queue in one of the two orders."""
    a, b = Echo("a"), Echo("b")
    ta, tb = ReportedDepth(a, depth=5), ReportedDepth(b, depth=0)    # a deep, b shallow
    mux = Mux("m", [ta, tb] if deep_first else [tb, ta], "least-depth", max_requests=10, max_wait=0.0, window=3)
    _route_one_at_a_time(mux, 6, 0)
    assert (a.calls, b.calls) == (0, 6)
    ta.reported, tb.reported = 1, 9     # b's queue grew (other callers), a drained
    _route_one_at_a_time(mux, 6, 1000)
    assert (a.calls, b.calls) == (6, 6)
    mux.close()


@pytest.mark.parametrize("dead_first", [True, False], ids=["dead-replica-first", "dead-replica-second"])
def test_mux_least_depth_skips_a_dead_replica_even_with_the_shortest_queue(dead_first):
    a, b = Echo("a"), Echo("b")
    ta, tb = ReportedDepth(a, depth=0), ReportedDepth(b, depth=7)
    ta.alive = lambda: False            # its slot expired: its queue looks empty, nobody serves it
    mux = Mux("m", [ta, tb] if dead_first else [tb, ta], "least-depth", max_requests=10, max_wait=0.0)
    _route_one_at_a_time(mux, 4, 0)
    assert (a.calls, b.calls) == (0, 4)
    mux.close()


def test_mux_least_depth_counts_the_callers_own_bundles_in_flight():
    """Bundles this caller already has in flight at a replica count toward its depth: with reported
    depths 3 and 0 and nothing answered yet, the shallow replica takes three, then the two are
    level (3 + 0 and 0 + 3, ties go to the one sent fewer) and they alternate. Ignoring its own
    bundles, a caller would pile all five onto the replica that reported 0."""
    gate = threading.Event()

    class Held(Echo):
        def compute(self, requests):
            assert gate.wait(30), "test gate never opened"
            return super().compute(requests)
    a, b = Held("a"), Held("b")
    ta, tb = ReportedDepth(a, depth=3, window=8), ReportedDepth(b, depth=0, window=8)
    ta._pool, tb._pool = ThreadPoolExecutor(8), ThreadPoolExecutor(8)   # all in flight at once
    mux = Mux("m", [ta, tb], "least-depth", max_requests=10, max_wait=0.0)
    try:
        futs = [mux._route(bundle(10, 10 * i)) for i in range(5)]    # routed while none is answered
        assert (ta.sent, tb.sent) == (1, 4)
    finally:
        gate.set()
    for i, f in enumerate(futs):
        assert np.array_equal(f.result(timeout=30), expected(bundle(10, 10 * i)))
    mux.close()


def test_mux_round_robin_alternates():
    ops = [Echo("a", 0.001), Echo("b", 0.001)]
    mux = Mux("m", [LocalTarget(o) for o in ops], "round-robin", max_requests=10, max_wait=0.0)
    b = bundle(200)
    assert np.array_equal(mux.compute(b), expected(b))
    assert ops[0].calls == ops[1].calls == 10
    mux.close()


def test_mux_repackets_to_the_preferred_size_and_merges_in_order():
    ops = [Echo("a"), Echo("b")]
    mux = Mux("m", [LocalTarget(o, preferred=30) for o in ops], max_requests=100, max_wait=0.0)
    b = bundle(100)
    assert np.array_equal(mux.compute(b), expected(b))
    assert max(ops[0].sizes + ops[1].sizes) <= 30 and mux.splits >= 1
    mux.close()


def test_backpressure_bounds_the_queue():
    """Window 1, room for 20 queued rows, 8 callers of 10 rows, replies held back: one bundle in
    flight, two calls queued, and the other five callers wait for room instead of queueing. The
    test waits for exactly that state (no sleep decides it); an unbounded queue never gets there."""
    gate = threading.Event()
    pool = ThreadPoolExecutor(2)
    dispatched = []

    def dispatch(b):
        dispatched.append(len(b))
        return pool.submit(lambda: (gate.wait(30), expected(b))[1])
    bt = Batcher(dispatch, max_requests=10, max_wait=0.0, window=1, max_queued=20)
    callers = ThreadPoolExecutor(8)
    futs = [callers.submit(bt.compute, bundle(10, 100 * i)) for i in range(8)]
    try:
        wait_until(lambda: bt.waiting_for_room == 5, 30, "five callers blocked by backpressure")
        assert bt._queued == 20 and dispatched == [10]
    finally:
        gate.set()
    for i, f in enumerate(futs):
        assert np.array_equal(f.result(timeout=30), expected(bundle(10, 100 * i)))
    assert sum(dispatched) == 80 and bt.waiting_for_room == 0
    bt.close()
