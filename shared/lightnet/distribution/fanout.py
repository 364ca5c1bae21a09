"""Setup tasks spread over the replicas of a node (photon chunks shot in parallel, then merged).

Every replica runs this with its own op instance. Tasks are handed out by an atomic counter; each
result is stored under its index; once all are in, every replica calls ``finish_setup`` with all
results in index order, so each ends exactly as ``op.setup()`` would have left it. A task taken
by a worker that died is redone by whoever notices.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np
import redis

from ..errors import ClusterError, CodecError
from ..lighting.facade import LightOp
from .codec import Header, decode, encode
from .keys import SessionKeys
from .guard import live_call

SETUP_TIMEOUT_S = 3600.0   # every task of a node's setup done within this, or the setup fails


def run_setup(op: LightOp, r: redis.Redis, keys: SessionKeys, network: str, node: str, worker: str,
              alive: Callable[[str], bool], max_bytes: int = 512 << 20,
              stop: threading.Event | None = None) -> dict:
    """Set ``op`` up, sharing its setup tasks with the other replicas; returns what this one did.
    ``stop`` set (the session ended) interrupts it with ClusterError."""
    stop = stop or threading.Event()
    n = op.setup_tasks()
    if n == 0:
        op.setup()
        return {"tasks": 0, "ran": 0}
    nxt, claims, results = keys.setup_next(node), keys.setup_claims(node), keys.setup_results(node)
    ran = 0

    def run(i: int) -> None:
        nonlocal ran
        # Only while the session lives: a result written after its end would recreate the hash
        # without an expiry (guard.py).
        live_call(r, keys.record, "hset", claims, str(i), f"{worker}|{time.time()}")
        part = op.run_setup_task(i)
        live_call(r, keys.record, "hset", results, str(i), encode(Header("data", network, node, f"setup:{i}"), part))
        ran += 1

    while True:
        if stop.is_set():
            # The session ended (or was given up) mid-setup: a deleted counter would restart at 0.
            raise ClusterError(f"node {node}: setup interrupted")
        i = int(live_call(r, keys.record, "incr", nxt)) - 1
        if i >= n:
            break
        run(i)
    deadline = time.monotonic() + SETUP_TIMEOUT_S
    while True:
        have = {int(k) for k in r.hkeys(results)}
        missing = [i for i in range(n) if i not in have]
        if not missing:
            break
        if time.monotonic() > deadline:
            raise ClusterError(f"node {node}: setup tasks {missing[:5]} not done within {SETUP_TIMEOUT_S:.0f}s")
        held = r.hgetall(claims)
        for i in missing:
            v = held.get(str(i).encode())
            who, _, t = (v.decode().partition("|") if v else ("", "", "0"))
            # Unclaimed (a worker died between counter and claim) or claimed by a dead worker.
            if (not who and time.time() - float(t or 0) > 2.0) or (who and who != worker and not alive(who)):
                run(i)
        if stop.wait(0.05):
            raise ClusterError(f"node {node}: setup interrupted")
    parts = []
    for i in range(n):
        raw = r.hget(results, str(i))
        try:
            arrays = decode(raw, max_bytes).arrays
        except CodecError as exc:
            raise ClusterError(f"node {node}: setup result {i} unusable: {exc}") from None
        bad = [k for k, a in arrays.items() if a.dtype.kind == "f" and not np.isfinite(a).all()]
        if bad:  # a kd-tree over NaN photons would give plausible wrong light, not an error
            raise ClusterError(f"node {node}: setup result {i}: non-finite values in {', '.join(bad)}")
        parts.append(arrays)
    op.finish_setup(parts)
    return {"tasks": n, "ran": ran}
