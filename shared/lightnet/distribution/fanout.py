"""Setup tasks spread over the replicas of a node (photon chunks shot in parallel, then merged).

Every replica runs this with its own op instance. Tasks are handed out by an atomic counter; each
result is stored under its index; once all are in, every replica calls ``finish_setup`` with all
results in index order, so each ends exactly as ``op.setup()`` would have left it. A task taken
by a worker that died is redone by whoever notices. The results are a ``SetupResults``: each is
fetched and decoded when read, so an op that says ``streams_setup()`` (a sharded photon map keeping
one shard) reads them one at a time and never holds the round's results at once; any other op gets
them all, as a list.

Two optional hooks of the facade extend it. An op whose setup goes in dependent rounds says so
with ``more_setup()``: the rounds run one after the other, each fanned out under its own keys (the
irradiance cache's fill; the photon map's precomputed irradiance, whose slices of sites are the
round after the shooting, so its costly part divides over the replicas too). An op that overrides
``export_state``/``import_state`` has its ``finish_setup`` run once: the first replica to claim
the round's build runs it and stores the exported arrays, the others fetch and import them; a
build claimed by a worker that died is claimed again and redone. That pays only where the build
costs more CPU than a fetch and CPU, not wall time, is short: the others wait for the build and
then pay the fetch (the photon map no longer does it: every replica builds its kd-trees in
parallel, 0.6 s against 0.6 s + a 0.13 s fetch, docs/performance.md).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Sequence
from typing import Callable

import numpy as np
import redis

from ..errors import ClusterError, CodecError
from ..lighting.facade import LightOp
from ..network.wrappers import Wrapper
from .codec import Header, decode, encode
from .keys import SessionKeys
from .guard import live_call

log = logging.getLogger(__name__)

SETUP_TIMEOUT_S = 3600.0   # every task of a node's setup done within this, or the setup fails
PROGRESS_EVERY_S = 0.25    # a replica publishes its node's setup progress at most this often (and at a round's end)


def _unwrapped(op: LightOp) -> LightOp:
    # The network may wrap a node (ThreadSplit, Memo, Counted); the optional hooks live on the op.
    while isinstance(op, Wrapper):
        op = op.inner
    return op


def run_setup(op: LightOp, r: redis.Redis, keys: SessionKeys, network: str, node: str, worker: str,
              alive: Callable[[str], bool], max_bytes: int = 512 << 20,
              stop: threading.Event | None = None) -> dict:
    """Set ``op`` up, sharing its setup tasks with the other replicas; returns what this one did:
    tasks (in all rounds), ran (by this replica), ran_rounds (ran, per round), rounds, built /
    adopted (rounds whose finished state this replica built and stored, or fetched from the
    builder), streamed (rounds whose results ``finish_setup`` read one at a time). ``stop`` set
    (the session ended) interrupts it with ClusterError."""
    stop = stop or threading.Event()
    base = _unwrapped(op)
    n = op.setup_tasks()
    if n == 0:
        op.setup()
        return {"tasks": 0, "ran": 0, "ran_rounds": [], "rounds": 0, "built": 0, "adopted": 0, "streamed": 0}
    # An op shares its built state when it overrides the facade's hooks (anything with setup tasks,
    # a LightOp or not, works without them).
    shares = getattr(type(base), "export_state", LightOp.export_state) is not LightOp.export_state
    report = {"tasks": 0, "ran": 0, "ran_rounds": [], "rounds": 0, "built": 0, "adopted": 0, "streamed": 0}
    rnd = 0
    while True:
        # progress counts this round's tasks: "global photons, tasks 12/31"
        stage = f"{getattr(base, 'setup_stage', lambda: 'setup')()}, tasks"
        parts, ran = _fan_out(op, r, keys, network, node, worker, alive, max_bytes, stop, rnd, n, stage)
        _publish(r, keys, node, stage, rnd, n, n)
        report["tasks"] += n
        report["ran"] += ran
        report["ran_rounds"].append(ran)
        if shares:
            report[_finish_once(base, list(parts), r, keys, network, node, worker, alive, max_bytes, stop, rnd)] += 1
        else:
            # An op whose finish_setup reads its results one at a time (a sharded photon map keeping
            # one shard) gets them decoded from Redis as it asks: never the round's results at once.
            streams = bool(getattr(base, "streams_setup", lambda: False)())
            op.finish_setup(parts if streams else list(parts))
            report["streamed"] += streams
        report["rounds"] += 1
        rnd += 1
        if not getattr(base, "more_setup", lambda: False)():
            return report
        n = op.setup_tasks()


def _fan_out(op: LightOp, r: redis.Redis, keys: SessionKeys, network: str, node: str, worker: str,
             alive: Callable[[str], bool], max_bytes: int, stop: threading.Event, rnd: int,
             n: int, stage: str = "setup") -> tuple["SetupResults", int]:
    """One round: the ``n`` tasks shared out, then every result, in index order (decoded when
    read, ``SetupResults``); and how many ran here. As its tasks finish, this replica publishes
    the round's progress (``stage``, results in of ``n``; ``keys.setup_progress``)."""
    if rnd == 0:
        nxt, claims, results = keys.setup_next(node), keys.setup_claims(node), keys.setup_results(node)
    else:
        nxt, claims, results = (keys.setup_round(node, rnd, w) for w in ("next", "claims", "results"))
    ran = 0
    said = [0.0]   # when this replica last published progress

    def run(i: int) -> None:
        nonlocal ran
        # Only while the session lives: a result written after its end would recreate the hash
        # without an expiry (guard.py).
        live_call(r, keys.record, "hset", claims, str(i), f"{worker}|{time.time()}")
        part = op.run_setup_task(i)
        live_call(r, keys.record, "hset", results, str(i),
                  encode(Header("data", network, node, f"setup:{rnd}:{i}"), part))
        ran += 1
        if time.monotonic() - said[0] >= PROGRESS_EVERY_S:
            said[0] = time.monotonic()
            _publish(r, keys, node, stage, rnd, int(r.hlen(results)), n)

    while True:
        if stop.is_set():
            # The session ended (or was given up) mid-setup: a deleted counter would restart at 0.
            raise ClusterError(f"node {node}: setup interrupted")
        i = int(live_call(r, keys.record, "incr", nxt)) - 1
        if i >= n:
            break
        run(i)
    deadline = time.monotonic() + SETUP_TIMEOUT_S
    unclaimed: dict[int, float] = {}   # task -> when this replica first saw it taken but unclaimed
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
            who = v.decode().partition("|")[0] if v else ""
            # Unclaimed for 2 s as seen here (a worker died between counter and claim; a task just
            # taken is claimed within microseconds) or claimed by a dead worker.
            first = unclaimed.setdefault(i, time.monotonic()) if not who else None
            if (first is not None and time.monotonic() - first > 2.0) or (who and who != worker and not alive(who)):
                run(i)
        if stop.wait(0.05):
            raise ClusterError(f"node {node}: setup interrupted")
    return SetupResults(r, results, n, max_bytes, node), ran


def _publish(r: redis.Redis, keys: SessionKeys, node: str, stage: str, rnd: int, done: int, total: int) -> None:
    """The node's setup progress into the session's progress hash (only while the session lives),
    a field per round (``node:r{rnd}``), so a reader polling slower than fast rounds still sees each
    one end. Several replicas write it: a reader keeps the highest ``done`` of a round."""
    try:
        live_call(r, keys.record, "hset", keys.setup_progress(), f"{node}:r{rnd}",
                  json.dumps({"node": node, "stage": stage, "round": rnd, "done": done, "total": total}))
    except redis.RedisError as exc:   # progress is not worth failing a setup for
        log.debug("node %s: setup progress not published: %s", node, exc)


class SetupResults(Sequence):
    """A finished round's results in index order, each fetched from Redis and decoded (and checked)
    when read, nothing kept: ``list()`` of it is what ``finish_setup`` used to get, and an op that
    streams (``streams_setup()``) reads it one result at a time, as often as it needs."""

    def __init__(self, r: redis.Redis, key: str, n: int, max_bytes: int, node: str):
        self.r, self.key, self.n, self.max_bytes, self.node = r, key, int(n), max_bytes, node

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(self.n))]
        if not -self.n <= i < self.n:
            raise IndexError(f"setup result {i} of {self.n}")
        i %= self.n
        return _decoded(self.r.hget(self.key, str(i)), self.max_bytes, self.node, f"setup result {i}")


def _decoded(raw, max_bytes: int, node: str, what: str) -> dict[str, np.ndarray]:
    try:
        msg = decode(raw, max_bytes)
    except CodecError as exc:
        raise ClusterError(f"node {node}: {what} unusable: {exc}") from None
    return _checked(msg.arrays, node, what)


def _checked(arrays: dict[str, np.ndarray], node: str, what: str) -> dict[str, np.ndarray]:
    bad = [k for k, a in arrays.items() if a.dtype.kind == "f" and not np.isfinite(a).all()]
    if bad:  # a kd-tree over NaN photons would give plausible wrong light, not an error
        raise ClusterError(f"node {node}: {what}: non-finite values in {', '.join(bad)}")
    return arrays


def _finish_once(op: LightOp, parts: list[dict[str, np.ndarray]], r: redis.Redis, keys: SessionKeys,
                 network: str, node: str, worker: str, alive: Callable[[str], bool], max_bytes: int,
                 stop: threading.Event, rnd: int) -> str:
    """Finish round ``rnd`` on one replica only: the first to claim the build (HSETNX) runs
    ``finish_setup`` and stores ``export_state()``; the others wait and ``import_state`` it. A claim
    held by a dead worker is dropped and the build redone. Returns "built" or "adopted"."""
    build, state, field = keys.setup_build(node), keys.setup_state(node), str(rnd)
    deadline = time.monotonic() + SETUP_TIMEOUT_S
    while True:
        raw = r.hget(state, field)
        if raw is not None:
            what = f"setup state of round {rnd}"
            try:
                msg = decode(raw, max_bytes)
            except CodecError as exc:
                raise ClusterError(f"node {node}: {what} unusable: {exc}") from None
            if (msg.meta or {}).get("finish") == "each":
                op.finish_setup(parts)   # the builder's state was too large to store: finish here
                return "built"
            op.import_state(_checked(msg.arrays, node, what))
            return "adopted"
        if live_call(r, keys.record, "hsetnx", build, field, f"{worker}|{time.time()}") == 1:
            try:
                op.finish_setup(parts)
                arrays = op.export_state() or {}
            except BaseException:
                r.hdel(build, field)   # let another replica try rather than wait on a live worker
                raise
            blob = encode(Header("data", network, node, f"setup-state:{rnd}"), arrays)
            if len(blob) > max_bytes:
                # The others could not decode it: each finishes itself (as before sharing existed).
                log.warning("node %s: setup state of %d bytes exceeds setup_max_bytes (%d); every replica "
                            "builds its own", node, len(blob), max_bytes)
                blob = encode(Header("data", network, node, f"setup-state:{rnd}"), {}, {"finish": "each"})
            live_call(r, keys.record, "hset", state, field, blob)
            return "built"
        v = r.hget(build, field)
        who = v.decode().partition("|")[0] if v else ""
        if who and (who == worker or not alive(who)):
            # The builder died before storing the state (or it was this worker, in an attempt that
            # failed): drop its claim; the next pass claims the build anew (HSETNX picks one).
            r.hdel(build, field)
        if time.monotonic() > deadline:
            raise ClusterError(f"node {node}: setup state of round {rnd} not built within {SETUP_TIMEOUT_S:.0f}s")
        if stop.wait(0.05):
            raise ClusterError(f"node {node}: setup interrupted")
