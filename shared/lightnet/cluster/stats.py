"""What the cluster is doing now: live workers by kind, and per session each cluster node's queues
and throughput. Rates are differences between two samples (at most one sample per ``min_interval``).
"""

from __future__ import annotations

import json
import logging
import threading
import time

import redis

from ..distribution.keys import GROUP, SESSION_JOBS, SESSIONS, SessionKeys, worker_alive
from ..distribution.placement import cluster_nodes, slot_key, streamed_nodes, work_streams
from ..errors import ClusterError
from . import session

WORKER_KINDS = ("lightop", "mux", "renderer", "coordinator")
STAT_FIELDS = ("requests", "bundles", "in_flight")   # the counters a serving worker publishes, in this order
log = logging.getLogger("lightnet.cluster_stats")


def parse_stats(raw: bytes) -> dict[str, int] | None:
    """One worker's stats entry (JSON of non-negative integer counters), or None if it is malformed:
    the hash is written by workers, so one bad entry must not take the whole cluster view down."""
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

    def snapshot(self) -> dict:
        with self._lock:
            now = time.monotonic()
            if self._last is not None and now - self._last_t < self.min_interval:
                return self._last
            snap = self._sample(now)
            self._last, self._last_t = snap, now
            return snap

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
                reqs, bundles, in_flight = (sum(v[f] for v in mine) for f in STAT_FIELDS)
                key = (sid, name)
                seen.add(key)
                prev = self._prev.get(key)
                rps = bps = 0.0
                if prev is not None and now > prev[0]:
                    dt = now - prev[0]
                    rps, bps = max(0, reqs - prev[1]) / dt, max(0, bundles - prev[2]) / dt
                self._prev[key] = (now, reqs, bundles)
                nodes.append({"name": name, "op": spec.op, "replicas": spec.replicas, "replicas_alive": alive,
                              "stream_length": length, "pending": pending, "waiting": max(0, length - pending), "in_flight": in_flight,
                              "requests": reqs, "requests_per_s": round(rps, 1), "bundles_per_s": round(bps, 2)})
            sessions.append({"session": sid, "network": rec.network, "job": jobs.get(sid), "nodes": nodes})
        self._prev = {k: v for k, v in self._prev.items() if k in seen}
        self._warned &= {s["session"] for s in sessions}
        return {"workers": self.workers(), "sessions": sessions}
