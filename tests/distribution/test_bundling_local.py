"""Batcher and Mux without Redis: packing, the window of W bundles, routing, re-packeting."""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest

from lightnet.distribution.batcher import Batcher
from lightnet.distribution.proxy import Mux
from lightnet.distribution.target import LocalTarget
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import LightOp, NodeContext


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


def test_mux_least_depth_prefers_the_fast_replica():
    fast, slow = Echo("fast"), Echo("slow", delay=0.03)
    targets = [LocalTarget(fast, window=3), LocalTarget(slow, window=3)]
    mux = Mux("m", targets, "least-depth", max_requests=64, max_wait=0.0, window=3)
    b = bundle(64 * 60)
    assert np.array_equal(mux.compute(b), expected(b))
    assert fast.calls > 3 * slow.calls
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
    gate = threading.Event()
    pool = ThreadPoolExecutor(2)
    bt = Batcher(lambda b: pool.submit(lambda: (gate.wait(5), expected(b))[1]), max_requests=10,
                 max_wait=0.0, window=1, max_queued=20)
    started = []

    def call(i):
        started.append(i)
        return bt.compute(bundle(10, 100 * i))
    callers = ThreadPoolExecutor(8)
    futs = [callers.submit(call, i) for i in range(8)]
    time.sleep(0.3)
    assert bt._queued <= 20 + 10   # bounded: callers block instead of queueing without limit
    gate.set()
    for i, f in enumerate(futs):
        assert np.array_equal(f.result(timeout=10), expected(bundle(10, 100 * i)))
    bt.close()
