"""``lightnet serve lightop``: hosts the LightOps a session's manifest places on the cluster.

For each cluster node the worker may serve, it claims one free replica slot (a spare claims a
slot whose holder died), builds the op with the network builder (its inputs: local ops or
proxies), runs setup with the node's other replicas, then serves the replica's stream, the
node's shared stream, and the streams of sibling replicas whose holder is gone.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Callable, NamedTuple

from ..distribution import slots
from ..distribution.fanout import run_setup
from ..distribution.host import OpHost
from ..distribution.placement import ClusterPlacement, cluster_nodes
from ..distribution.slots import SlotWatch
from ..errors import ClusterError, SessionEnded
from ..lighting.facade import LightOp
from .base import WorkerSession, ServiceWorker

log = logging.getLogger("lightnet.lightop")


class _Slot:
    def __init__(self, node: str, index: int | str, key: str):
        self.node, self.index, self.key = node, index, key
        self.host: OpHost | None = None
        self.network = None
        self.thread: threading.Thread | None = None
        self.lost = False


class _Served(NamedTuple):
    """What a slot's OpHost serves: the op, the streams it reads and reclaims, its pool, setup counts."""

    op: LightOp
    streams: Callable[[], list[str]]
    reclaim: Callable[[], list[str]]
    threads: int
    setup: dict


class LightOpSession(WorkerSession):
    """The replicas (or muxes) this worker serves in one session."""

    def __init__(self, worker: "LightOpWorker", rec):
        super().__init__(worker, rec)
        self.slots: dict[str, _Slot] = {}
        self.failed: set[str] = set()   # nodes whose setup failed here: not claimed again this session
        mux = worker.kind == "mux"
        self.candidates = [spec.name for spec in cluster_nodes(self.manifest)
                           if (worker.nodes is None or spec.name in worker.nodes)
                           and (not mux or (spec.replicas > 1 and self.options.mux == "service"))]

    def tick(self) -> None:
        r, ttl = self.worker.r, self.options.slot_ttl_ms
        self._publish_stats(r, ttl)
        held = [s for s in list(self.slots.values()) if not s.lost]
        for s, renewed in zip(held, slots.renew_all(r, [s.key for s in held], self.worker.id, ttl)):
            if not renewed:
                if not slots.claim(r, s.key, self.worker.id, ttl, record=self.keys.record):
                    log.warning("lost slot %s", s.key)
                    s.lost = True
                    if s.host:
                        # Not here: stop() joins the host's threads and waits for its running bundles,
                        # and this tick must go on renewing the other slots (they would expire too).
                        threading.Thread(target=s.host.stop, name=f"stop-{s.key}", daemon=True).start()
                    del self.slots[s.node]
        # One new slot per tick: with several workers polling, the slots of a network spread over
        # them instead of the first worker to look taking every node.
        for node in self.candidates:
            if node in self.slots or node in self.failed:
                continue
            spec = self.manifest.nodes[node]
            for i in (["mux"] if self.worker.kind == "mux" else range(spec.replicas)):
                key = self.keys.slot(node, i)
                if slots.claim(r, key, self.worker.id, ttl, record=self.keys.record):
                    s = self.slots[node] = _Slot(node, i, key)
                    s.thread = threading.Thread(target=self._serve, args=(s,), name=f"slot-{node}-{i}", daemon=True)
                    s.thread.start()
                    return

    def _publish_stats(self, r, ttl: int) -> None:
        """Counters of the replicas served here, for the coordinator's /v1/cluster and /metrics."""
        stats = {f"{s.node}:{s.index}": json.dumps({"requests": s.host.requests, "bundles": s.host.worker.done,
                                                    "in_flight": s.host.worker.fill(),
                                                    "compute_seconds": round(s.host.compute_seconds, 6),
                                                    "worker": self.worker.id, "at": time.time()})
                 for s in self.slots.values() if s.host is not None}
        if stats:
            p = r.pipeline(transaction=False)
            p.hset(self.keys.stats, mapping=stats)
            p.pexpire(self.keys.stats, 10 * ttl)  # written after the session ended, it still goes
            p.execute()

    def _serve(self, s: _Slot) -> None:
        try:
            self._start(s)
        except Exception as exc:
            # Give the replica up, so a spare worker may take it: a slot held (and renewed) by a worker
            # whose setup failed would stay unserved for the rest of the session.
            self.failed.add(s.node)
            self.slots.pop(s.node, None)
            s.lost = True
            if s.host is not None:
                s.host.stop()
            slots.release(self.worker.r, s.key, self.worker.id)
            if isinstance(exc, SessionEnded) or self.stop.is_set():
                log.info("slot %s: session ended during setup", s.key)
                return
            log.exception("slot %s: setup failed", s.key)
            self.report_failed(f"{s.node}:{s.index}", exc)

    def _start(self, s: _Slot) -> None:
        t0 = time.perf_counter()
        mux = s.index == "mux"
        placement = ClusterPlacement(self.scene(), self.manifest, self.keys, self.channel(), self.options,
                                     hosted=set() if mux else {s.node}, roots=[s.node], embedded_mux=mux)
        t1 = time.perf_counter()
        served = self._mux_slot(s, placement) if mux else self._replica_slot(s, placement)
        if self.stop.is_set() or s.lost:
            return
        r, k, options = self.worker.r, self.keys, self.options
        s.host = OpHost(r, k, self.rec.network, s.node, served.op, self.worker.id, served.streams, served.reclaim,
                        threads=served.threads, idle_ms=options.idle_ms, max_deliveries=options.max_deliveries,
                        max_bytes=options.max_bytes, preferred=options.preferred).start()
        if self.stop.is_set():  # the session ended while we set up: leave() may have missed this host
            s.host.stop()
            return
        report = {"scene_seconds": self.scene_seconds, "build_seconds": t1 - t0,
                  "setup_seconds": time.perf_counter() - t1, **served.setup}
        self.report_ready(f"{s.node}:{s.index}", report)
        log.info("serving %s (%s)", s.key, report)

    def _mux_slot(self, s: _Slot, placement: ClusterPlacement) -> _Served:
        """A mux service: the node's Mux, fed by the node's mux stream."""
        spec = self.manifest.nodes[s.node]
        streams = [self.keys.mux_in(s.node)]
        return _Served(placement.proxy(spec), lambda: streams, lambda: streams, self.options.window * spec.replicas,
                       {"tasks": 0, "ran": 0})

    def _replica_slot(self, s: _Slot, placement: ClusterPlacement) -> _Served:
        """A replica: the real op, set up with its siblings, fed by its own stream, the node's shared
        stream and the streams of siblings whose holder is gone."""
        r, k = self.worker.r, self.keys
        spec = self.manifest.nodes[s.node]
        net = s.network = placement.build(seed=self.settings.seed)
        for name in self.manifest.order():
            if name != s.node and not self.stop.is_set():
                net.nodes[name].setup()
        op = net.nodes[s.node]
        setup = run_setup(op, r, k, self.rec.network, s.node, self.worker.id, self.worker.alive,
                          self.options.setup_max_bytes, stop=self.stop)
        watch = SlotWatch(r, [k.slot(s.node, i) for i in range(spec.replicas)])
        mine, shared = k.replica(s.node, s.index), k.shared(s.node)
        siblings = [k.replica(s.node, i) for i in range(spec.replicas)]
        adopted: set[str] = set()

        def streams() -> list[str]:
            # A sibling whose holder is gone leaves undelivered bundles: adopt its stream.
            held = watch.held()
            orphans = [st for i, st in enumerate(siblings) if i != s.index and not held[i]]
            if set(orphans) - adopted:
                log.info("adopting orphaned streams %s", sorted(set(orphans) - adopted))
            adopted.clear()
            adopted.update(orphans)
            return [mine, shared] + orphans
        return _Served(op, streams, lambda: siblings + [shared], spec.threads, setup)

    def leave(self) -> None:
        self.stop.set()
        if self._channel is not None:
            # Wake nested calls first: a pool thread blocked on a remote input would hold up stop().
            self._channel.fail_all(ClusterError(f"session {self.rec.session} ended"))
        for s in list(self.slots.values()):
            if s.host:
                s.host.stop()
                log.info("slot %s: %d bundles, %d requests, %.3fs computing", s.key, s.host.worker.done,
                         s.host.requests, s.host.compute_seconds)
            if s.network is not None:
                s.network.close()
            slots.release(self.worker.r, s.key, self.worker.id)
        super().leave()


class LightOpWorker(ServiceWorker):
    """A process that serves LightOp replicas of whatever sessions need them."""

    kind = "lightop"

    def __init__(self, url: str, nodes: list[str] | None = None, **kw):
        super().__init__(url, **kw)
        self.nodes = set(nodes) if nodes else None

    def join(self, rec) -> LightOpSession:
        return LightOpSession(self, rec)


class MuxWorker(LightOpWorker):
    """``lightnet serve mux``: a Mux for each replicated node, fed by the node's mux stream."""

    kind = "mux"
