"""``/metrics``: Prometheus text from the cluster's state in Redis plus this process's job timings."""

from __future__ import annotations

import logging
import threading
import time

from prometheus_client import CollectorRegistry, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

from lightnet.cluster.stats import ClusterSampler
from lightnet.jobs.store import JobStore

log = logging.getLogger("lightnet.coordinator.metrics")
PHASE_BUCKETS = (0.01, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800)


# Per session and cluster node: (the /v1/cluster field, its family, metric name, help)
_NODE_METRICS = (
    ("stream_length", GaugeMetricFamily, "lightnet_node_stream_length", "bundles in a node's streams not yet answered"),
    ("pending", GaugeMetricFamily, "lightnet_node_pending", "bundles delivered to a worker, not acknowledged"),
    ("in_flight", GaugeMetricFamily, "lightnet_node_in_flight", "bundles a node's live workers have taken, unfinished"),
    ("requests", CounterMetricFamily, "lightnet_node_requests", "requests served by a node's cluster replicas"),
    ("requests_per_s", GaugeMetricFamily, "lightnet_node_requests_per_second", "requests/s served by a node"),
    ("bundles_per_s", GaugeMetricFamily, "lightnet_node_bundles_per_second", "bundles/s served by a node"))


# A scrape reads Redis at most once this often (its commands grow with sessions and jobs); scrapes
# in between get the same families. Jobs are counted over the newest MAX_COUNTED only.
CACHE_S = 1.0
MAX_COUNTED = 1000


class _ClusterCollector:
    def __init__(self, sampler: ClusterSampler, store: JobStore):
        self.sampler, self.store = sampler, store
        self._lock = threading.Lock()
        self._at, self._families = -CACHE_S, []

    def collect(self):
        with self._lock:   # concurrent scrapes wait for one read of Redis, not one each
            if time.monotonic() - self._at >= CACHE_S:
                self._families = list(self._read())
                self._at = time.monotonic()
            families = self._families
        yield from families

    def _read(self):
        nodes = [(field, family(name, doc, labels=["session", "node"])) for field, family, name, doc in _NODE_METRICS]
        jobs = GaugeMetricFamily("lightnet_jobs", "jobs by state", labels=["state"])
        workers = GaugeMetricFamily("lightnet_workers", "live workers by kind", labels=["kind"])
        try:
            snap = self.sampler.snapshot()
            counts = self.store.counts(MAX_COUNTED)
        except Exception as exc:  # noqa: BLE001 - a scrape while Redis is down still answers
            log.warning("metrics: %s", exc)
            return
        for s in snap["sessions"]:
            for n in s["nodes"]:
                for field, family in nodes:
                    family.add_metric([s["session"], n["name"]], n[field])
        for st, c in counts.items():
            jobs.add_metric([st], c)
        for kind, ids in snap["workers"].items():
            workers.add_metric([kind], len(ids))
        yield from (family for _, family in nodes)
        yield from (jobs, workers)


class Metrics:
    """A registry per app (tests run several apps in one process)."""

    def __init__(self, sampler: ClusterSampler, store: JobStore):
        self.registry = CollectorRegistry()
        self.registry.register(_ClusterCollector(sampler, store))
        self.phase = Histogram("lightnet_job_phase_seconds", "job phase durations (this coordinator's jobs)",
                               ["phase"], buckets=PHASE_BUCKETS, registry=self.registry)
        self.job = Histogram("lightnet_job_seconds", "POST-to-done time of jobs this coordinator finished",
                             buckets=PHASE_BUCKETS, registry=self.registry)

    def on_phase(self, name: str, seconds: float) -> None:
        self.phase.labels(name).observe(seconds)

    def on_done(self, job: dict | None) -> None:
        if job and job.get("finished") and job.get("created"):
            self.job.observe(max(0.0, job["finished"] - job["created"]))
