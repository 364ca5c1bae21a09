"""``lightnet serve lightop``: hosts the LightOps a session's manifest places on the cluster.

For each cluster node the worker may serve, it claims one free replica slot (a spare claims a
slot whose holder died), builds the op with the network builder (its inputs: local ops or
proxies), runs setup with the node's other replicas, then serves the replica's stream, the
node's shared stream, and the streams of sibling replicas whose holder is gone.

The nodes of a collocation group (``group:`` in the manifest) are claimed together: one slot per
group replica, one network with every member hosted (calls between members are in-process), setup
for every member, and one OpHost per entry node (a member asked from outside the group).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Callable, NamedTuple

from .. import logs
from ..cpuclock import thread_cpu
from ..distribution import slots
from ..distribution.fanout import run_setup
from ..distribution.guard import live_call
from ..distribution.host import OpHost
from ..distribution.placement import ClusterPlacement, Counted, cluster_nodes, node_slots
from ..distribution.slots import SlotWatch
from ..errors import ClusterError, SessionEnded
from ..lighting.facade import LightOp
from .base import WorkerSession, ServiceWorker
from .cost_model import rss_bytes

log = logging.getLogger("lightnet.lightop")
GROUP_UNIT = "group:"   # prefix of a group's unit in LightOpSession.slots (no node name has a colon)


class _Slot:
    """One slot this worker holds: a node's replica (or mux), or a group's replica (``group`` set,
    ``node`` is then the group's name)."""

    def __init__(self, node: str, index: int | str, key: str, members: list[str] | None = None,
                 group: str | None = None):
        self.node, self.index, self.key = node, index, key
        self.group = group
        self.members = members or [node]       # the nodes whose ready reports and stats this slot writes
        self.hosts: dict[str, OpHost] = {}     # node -> its OpHost (a group: its entry nodes only)
        self.counted: dict[str, Counted] = {}  # a group's members: requests counted in-process
        self.setup: dict[str, dict] = {}       # member -> its setup's measures (the cost model's)
        self.network = None
        self.thread: threading.Thread | None = None
        self.lost = False

    @property
    def host(self) -> OpHost | None:
        """The OpHost of an ungrouped slot's node."""
        return self.hosts.get(self.node)

    @host.setter
    def host(self, h: OpHost) -> None:
        self.hosts[self.node] = h

    def fields(self) -> list[str]:
        """Its fields in the session's ready and stats hashes: ``node:replica`` per member."""
        return [f"{m}:{self.index}" for m in self.members]

    def stop_hosts(self) -> None:
        for node, h in list(self.hosts.items()):
            h.stop()
            # as leave() logs them: a slot lost at the session's end is counted too
            log.info("slot %s: %s: %d bundles, %d requests, %.3fs computing", self.key, node, h.worker.done,
                     h.requests, h.compute_seconds)


class _Served(NamedTuple):
    """What one OpHost of a slot serves: the op, the streams it reads and reclaims, its pool."""

    op: LightOp
    streams: Callable[[], list[str]]
    reclaim: Callable[[], list[str]]
    threads: int


class LightOpSession(WorkerSession):
    """The replicas (or muxes, or group replicas) this worker serves in one session."""

    def __init__(self, worker: "LightOpWorker", rec):
        super().__init__(worker, rec)
        self.slots: dict[str, _Slot] = {}   # unit (a node's name, or GROUP_UNIT + a group's) -> its slot
        self.failed: set[str] = set()   # units whose setup failed here: not claimed again this session
        self.groups = self.manifest.groups()
        mux = worker.kind == "mux"
        # (unit, node or group name, group or None): a group is one unit, claimed whole; a worker
        # filtered with --nodes serves it if the filter names the group or any of its members.
        self.candidates: list[tuple[str, str, str | None]] = []
        for spec in cluster_nodes(self.manifest):
            if worker.nodes is not None and spec.name not in worker.nodes and spec.group not in worker.nodes:
                continue
            if mux:
                if spec.replicas > 1 and self.options.mux == "service":
                    self.candidates.append((spec.name, spec.name, None))
            elif spec.group is None:
                self.candidates.append((spec.name, spec.name, None))
            elif GROUP_UNIT + spec.group not in {c[0] for c in self.candidates}:
                self.candidates.append((GROUP_UNIT + spec.group, spec.group, spec.group))

    def tick(self) -> None:
        r, ttl = self.worker.r, self.options.slot_ttl_ms
        self._publish_stats(r, ttl)
        held = [(u, s) for u, s in list(self.slots.items()) if not s.lost]
        for (unit, s), renewed in zip(held, slots.renew_all(r, [s.key for _, s in held], self.worker.id, ttl)):
            if not renewed:
                if not slots.claim(r, s.key, self.worker.id, ttl, record=self.keys.record):
                    log.warning("lost slot %s", s.key)
                    s.lost = True
                    if s.hosts:
                        # Not here: stop() joins the host's threads and waits for its running bundles,
                        # and this tick must go on renewing the other slots (they would expire too).
                        threading.Thread(target=s.stop_hosts, name=f"stop-{s.key}", daemon=True).start()
                    del self.slots[unit]
        # One new slot per tick: with several workers polling, the slots of a network spread over
        # them instead of the first worker to look taking every node.
        for unit, name, group in self.candidates:
            if unit in self.slots or unit in self.failed:
                continue
            spec = self.manifest.nodes[self.groups[group][0] if group else name]
            members = self.groups[group] if group else [name]
            for i in (["mux"] if self.worker.kind == "mux" else range(spec.replicas)):
                key = self.keys.group_slot(group, i) if group else self.keys.slot(name, i)
                if slots.claim(r, key, self.worker.id, ttl, record=self.keys.record):
                    s = self.slots[unit] = _Slot(name, i, key, members, group)
                    s.thread = threading.Thread(target=self._serve, args=(unit, s), name=f"slot-{name}-{i}",
                                                daemon=True)
                    s.thread.start()
                    return

    def _publish_stats(self, r, ttl: int) -> None:
        """Counters of the replicas served here, for the coordinator's /v1/cluster and /metrics: a
        group replica writes one entry per member (its requests counted in-process, its bundles
        those that came through its stream: none for a member only its group asks)."""
        stats = {}
        for s in list(self.slots.values()):
            if not s.hosts:
                continue
            for m, field in zip(s.members, s.fields()):
                host, c = s.hosts.get(m), s.counted.get(m)
                if host is None and c is None:
                    continue
                # A member asked only in-process (c, no host) moves no bytes; its CPU is Counted's.
                wire = {f: getattr(host, f) if host else 0 for f in ("bytes_in", "bytes_out", "wire_in", "wire_out")}
                stats[field] = json.dumps({"requests": c.requests if c else host.requests,
                                           "bundles": host.worker.done if host else 0,
                                           "in_flight": host.worker.fill() if host else 0,
                                           "compute_seconds": round((c or host).compute_seconds, 6),
                                           "cpu_seconds": round((c or host).cpu_seconds, 6), **wire,
                                           **s.setup.get(m, {}),
                                           "worker": self.worker.id, "at": time.time()})
        if stats:
            # Only while the session lives (guard.py): a tick that runs just after the session ended
            # must not bring its stats hash back. The expiry is a second net for a worker that dies.
            try:
                live_call(r, self.keys.record, "hset", self.keys.stats, *(x for kv in stats.items() for x in kv))
            except SessionEnded:
                return
            r.pexpire(self.keys.stats, 10 * ttl)

    def _serve(self, unit: str, s: _Slot) -> None:
        # this slot thread's lines name the session and node (lightnet/logs.py; the worker is the process's)
        logs.set_fields(session=self.rec.session, node=s.node)
        try:
            self._start(s)
        except Exception as exc:
            # Give the replica up, so a spare worker may take it: a slot held (and renewed) by a worker
            # whose setup failed would stay unserved for the rest of the session.
            self.failed.add(unit)
            self.slots.pop(unit, None)
            s.lost = True
            s.stop_hosts()
            slots.release(self.worker.r, s.key, self.worker.id)
            if isinstance(exc, SessionEnded) or self.stop.is_set():
                log.info("slot %s: session ended during setup", s.key)
                return
            log.exception("slot %s: setup failed", s.key)
            for field in s.fields():
                self.report_failed(field, exc)

    def _start(self, s: _Slot) -> None:
        t0 = time.perf_counter()
        mux = s.index == "mux"
        roots = self.manifest.group_entries(s.group, self.settings.aovs) if s.group else [s.node]
        placement = ClusterPlacement(self.scene(), self.manifest, self.keys, self.channel(), self.options,
                                     hosted=set() if mux else set(s.members), roots=roots, embedded_mux=mux,
                                     replica=s.index, hosts=s.hosts)   # hosts: a shard's ShardHost
        t1 = time.perf_counter()
        if mux:
            served, setups = {s.node: self._mux_slot(s, placement)}, {s.node: {"tasks": 0, "ran": 0}}
        else:
            served, setups = self._replica_slot(s, placement, roots)
        if self.stop.is_set() or s.lost:
            return
        r, k, options = self.worker.r, self.keys, self.options
        for node, sv in served.items():
            s.hosts[node] = OpHost(r, k, self.rec.network, node, sv.op, self.worker.id, sv.streams, sv.reclaim,
                                   threads=sv.threads, idle_ms=options.idle_ms,
                                   max_deliveries=options.max_deliveries, max_bytes=options.max_bytes,
                                   preferred=options.preferred).start()
        s.counted = placement.counted
        if self.stop.is_set():  # the session ended while we set up: leave() may have missed these hosts
            s.stop_hosts()
            return
        base = {"scene_seconds": self.scene_seconds, "build_seconds": t1 - t0,
                "setup_seconds": time.perf_counter() - t1}
        for m, field in zip(s.members, s.fields()):
            report = {**base, **setups[m]}
            if s.group:
                report["group"] = s.group
            self.report_ready(field, report)
        log.info("serving %s (%s)", s.key, ", ".join(served) if s.group else base)

    def _mux_slot(self, s: _Slot, placement: ClusterPlacement) -> _Served:
        """A mux service: the node's Mux, fed by the node's mux stream."""
        spec = self.manifest.nodes[s.node]
        streams = [self.keys.mux_in(s.node)]
        return _Served(placement.proxy(spec), lambda: streams, lambda: streams, self.options.window * spec.replicas)

    def _replica_slot(self, s: _Slot, placement: ClusterPlacement,
                      entries: list[str]) -> tuple[dict[str, _Served], dict[str, dict]]:
        """A replica (of a node, or of a group): the real ops, set up with their siblings (each
        hosted node's setup tasks shared with that node's other replicas), each entry node fed by
        its own stream, the node's shared stream and the streams of siblings whose holder is gone.
        Returns what each entry node serves, and each hosted node's setup counts."""
        r, k = self.worker.r, self.keys
        rss = rss_bytes()   # the first member's memory counts its build too
        net = s.network = placement.build(seed=self.settings.seed)
        setups: dict[str, dict] = {}
        for name in self.manifest.order():   # inputs first: a member's setup may ask another member
            if name in s.members:
                t, c = time.perf_counter(), thread_cpu()
                setups[name] = run_setup(net.nodes[name], r, k, self.rec.network, name, self.worker.id,
                                         self.worker.alive, self.options.setup_max_bytes, stop=self.stop)
                # Measured here, for the cost model: CPU (this thread's and the op's pools',
                # cpuclock.py), wall, and the RSS this setup added (other slots of this process
                # setting up at the same time add theirs too: an upper bound then).
                now = rss_bytes()
                s.setup[name] = {"setup_cpu_seconds": round(thread_cpu() - c, 6),
                                 "setup_seconds": round(time.perf_counter() - t, 6),
                                 "memory_bytes": max(0, now - rss)}
                rss = now
            elif not self.stop.is_set():
                net.nodes[name].setup()
        spec = self.manifest.nodes[s.members[0]]
        watch = SlotWatch(r, node_slots(k, spec))   # a group's members share their replicas' slots
        served = {}
        for node in entries:
            streams, reclaim = self._replica_streams(node, s.index, spec.replicas, watch)
            served[node] = _Served(net.nodes[node], streams, reclaim, self.manifest.nodes[node].threads)
        return served, setups

    def _replica_streams(self, node: str, index: int, replicas: int, watch: SlotWatch):
        """The streams replica ``index`` of ``node`` reads (its own, the shared one, orphaned
        siblings') and those it reclaims pending entries from."""
        k = self.keys
        mine, shared = k.replica(node, index), k.shared(node)
        siblings = [k.replica(node, i) for i in range(replicas)]
        adopted: set[str] = set()

        def streams() -> list[str]:
            # A sibling whose holder is gone leaves undelivered bundles: adopt its stream.
            held = watch.held()
            orphans = [st for i, st in enumerate(siblings) if i != index and not held[i]]
            if set(orphans) - adopted:
                log.info("adopting orphaned streams %s", sorted(set(orphans) - adopted))
            adopted.clear()
            adopted.update(orphans)
            return [mine, shared] + orphans
        return streams, lambda: siblings + [shared]

    def leave(self) -> None:
        self.stop.set()
        if self._channel is not None:
            # Wake nested calls first: a pool thread blocked on a remote input would hold up stop().
            self._channel.fail_all(ClusterError(f"session {self.rec.session} ended"))
        for s in list(self.slots.values()):
            for node, host in list(s.hosts.items()):
                host.stop()
                log.info("slot %s: %s: %d bundles, %d requests, %.3fs computing", s.key, node, host.worker.done,
                         host.requests, host.compute_seconds)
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
