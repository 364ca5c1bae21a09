"""What the cluster is doing now: live workers by kind, and per session each cluster node's queues
and throughput. Rates are differences between two samples (at most one sample per ``min_interval``).
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time

import redis

from ..distribution.keys import GROUP, SESSION_JOBS, SESSIONS, SessionKeys, worker_alive
from ..distribution.placement import cluster_nodes, slot_key, streamed_nodes, work_streams
from ..errors import ClusterError
from . import session

WORKER_KINDS = ("lightop", "mux", "renderer", "coordinator")
# What a serving worker publishes per replica (lightop_worker._publish_stats): integer counters, and
# seconds (floats allowed). The cost model (cost_model.py) reads the bytes, seconds and memory.
STAT_FIELDS = ("requests", "bundles", "in_flight", "bytes_in", "bytes_out", "wire_in", "wire_out", "memory_bytes")
SECONDS_FIELDS = ("compute_seconds", "cpu_seconds", "setup_seconds", "setup_cpu_seconds")
log = logging.getLogger("lightnet.cluster_stats")


def parse_stats(raw: bytes) -> dict[str, int | float] | None:
    """One worker's stats entry (JSON: non-negative integer counters ``STAT_FIELDS``, non-negative
    finite seconds ``SECONDS_FIELDS``; a missing one is 0), or None if it is malformed (a negative,
    NaN or infinite number, a string, a bool): the hash is written by workers, so one bad entry must
    not take the whole cluster view down."""
    try:
        doc = json.loads(raw)
    except (ValueError, TypeError):
        return None
    if not isinstance(doc, dict):
        return None
    out = {}
    for k in STAT_FIELDS:
        v = doc.get(k, 0)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            return None
        out[k] = v
    for k in SECONDS_FIELDS:
        v = doc.get(k, 0)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
            return None
        out[k] = float(v)
    return out


class ClusterSampler:
    """Snapshots of the cluster for /v1/cluster and /metrics (thread-safe, cached briefly)."""

    def __init__(self, r: redis.Redis, min_interval: float = 0.5):
        self.r = r
        self.min_interval = min_interval
        self._lock = threading.Lock()
        self._last: dict | None = None
        self._last_t = 0.0
        self._prev: dict[tuple[str, str], tuple[float, int, int]] = {}  # (session, node) -> (t, requests, bundles)
        self._warned: set[str] = set()  # sessions whose malformed stats were logged (once each)
        # node -> [requests, bundles] served since this process began sampling, summed over sessions:
        # each sample adds what a (session, node) served since the previous one (all of it the first
        # time the session is seen), so the totals never go down when a session ends and its
        # counters vanish (Prometheus counters, the coordinator's metrics.py). Not seen: what a
        # session served after its last sample before it ended.
        self._totals: dict[str, list[int]] = {}

    def snapshot(self) -> dict:
        with self._lock:
            now = time.monotonic()
            if self._last is not None and now - self._last_t < self.min_interval:
                return self._last
            snap = self._sample(now)
            self._last, self._last_t = snap, now
            return snap

    def node_totals(self) -> dict[str, tuple[int, int]]:
        """Per cluster node name, (requests, bundles) its replicas served over every session this
        sampler has seen since it started: monotonic, for counters (see ``_totals``)."""
        with self._lock:
            return {k: (v[0], v[1]) for k, v in self._totals.items()}

    def workers(self) -> dict[str, list[str]]:
        out = {}
        for kind in WORKER_KINDS:
            prefix = worker_alive(kind, "")
            out[kind] = sorted(k.decode()[len(prefix):] for k in self.r.scan_iter(match=prefix + "*", count=1000))
        return out

    def _stats(self, sid: str, raw: dict) -> dict[str, dict[str, int]]:
        out, bad = {}, []
        for k, v in raw.items():
            name = k.decode(errors="replace")
            got = parse_stats(v)
            if got is None:
                bad.append(name)
            else:
                out[name] = got
        if bad and sid not in self._warned:
            self._warned.add(sid)
            log.warning("session %s: skipping malformed worker stats %s (expected JSON integer counters)",
                        sid, ", ".join(sorted(bad)[:5]))
        return out

    def _sample(self, now: float) -> dict:
        r = self.r
        sessions = []
        jobs = {k.decode(): v.decode() for k, v in r.hgetall(SESSION_JOBS).items()}
        seen = set()
        for sid in sorted(k.decode() for k in r.hkeys(SESSIONS)):
            try:
                rec = session.read(r, sid)
            except ClusterError:
                continue
            if rec is None:
                continue
            keys = SessionKeys(sid)
            m = rec.parsed_manifest()
            stats = self._stats(sid, r.hgetall(keys.stats))
            nodes = []
            # A group member asked only inside its group has no streams (its requests are counted
            # by the group's worker all the same).
            streamed = {s.name for s in streamed_nodes(m, bool(rec.settings.get("aovs")))}
            for spec in cluster_nodes(m):
                name = spec.name
                streams = work_streams(keys, spec) if name in streamed else []
                p = r.pipeline(transaction=False)
                for st in streams:
                    p.xlen(st)
                for st in streams:
                    p.xpending(st, GROUP)
                for i in range(spec.replicas):
                    p.exists(slot_key(keys, spec, i))
                res = p.execute(raise_on_error=False)
                n = len(streams)
                length = sum(x for x in res[:n] if isinstance(x, int))
                pending = sum(int(x.get("pending", 0)) for x in res[n:2 * n] if isinstance(x, dict))
                alive = sum(1 for x in res[2 * n:] if x == 1)
                # The node's replicas only: a mux service ("node:mux") counts again what it passes on.
                mine = [stats[k] for k in (f"{name}:{i}" for i in range(spec.replicas)) if k in stats]
                reqs, bundles, in_flight = (sum(v[f] for v in mine) for f in ("requests", "bundles", "in_flight"))
                key = (sid, name)
                seen.add(key)
                prev = self._prev.get(key)
                tot = self._totals.setdefault(name, [0, 0])
                tot[0] += max(0, reqs - (prev[1] if prev is not None else 0))
                tot[1] += max(0, bundles - (prev[2] if prev is not None else 0))
                rps = bps = 0.0
                if prev is not None and now > prev[0]:
                    dt = now - prev[0]
                    rps, bps = max(0, reqs - prev[1]) / dt, max(0, bundles - prev[2]) / dt
                self._prev[key] = (now, reqs, bundles)
                # The work in the node's streams in CPU seconds (the autoscaler's measure, docs/deploy.md):
                # bundles not yet answered x the CPU seconds a bundle of this node took so far in this
                # session (cost_model.py's measure); 0 until its first bundles are answered.
                cpu = sum(v["cpu_seconds"] for v in mine)
                per_bundle = cpu / bundles if bundles else 0.0
                nodes.append({"name": name, "op": spec.op, "replicas": spec.replicas // spec.shards,
                              "shards": spec.shards, "replicas_alive": alive,
                              "stream_length": length, "pending": pending, "waiting": max(0, length - pending), "in_flight": in_flight,
                              "requests": reqs, "requests_per_s": round(rps, 1), "bundles_per_s": round(bps, 2),
                              "cpu_seconds": round(cpu, 6), "pending_cpu_seconds": round(length * per_bundle, 6)})
            sessions.append({"session": sid, "network": rec.network, "job": jobs.get(sid), "nodes": nodes})
        self._prev = {k: v for k, v in self._prev.items() if k in seen}
        self._warned &= {s["session"] for s in sessions}
        return {"workers": self.workers(), "sessions": sessions}
