"""``/metrics``: Prometheus text from the cluster's state in Redis plus this process's own counters.

What is a gauge and what is a counter (docs/http-api.md, Health and metrics):

* Gauges read from Redis describe the whole cluster now, so every coordinator reports the same
  values: queries take ``max by (node)`` (or ``max by (state)``) across coordinators, never ``sum``.
  They have no ``session`` label: a session lives for one job, and a label per session would make
  a new series per job for ever (Prometheus keeps them); they are summed over sessions per node.
* Counters never go down, so they cannot be read from per-session state that vanishes when the
  session ends. They are this process's monotonic totals (they start at 0 when it starts, which
  ``rate()`` and ``increase()`` understand as a reset):
  - ``lightnet_jobs_submitted_total``, ``lightnet_jobs_finished_total{state}``,
    ``lightnet_tiles_total`` count what this coordinator did (the jobs queued through its API, the
    state changes its runner or API made, the tiles its runner stored), each exactly once in the
    cluster: ``sum`` them across coordinators for the cluster's totals.
  - ``lightnet_node_requests_total{node}`` and ``lightnet_node_bundles_total{node}`` are what
    this coordinator's samples of the cluster saw the node's replicas serve (``ClusterSampler``
    adds each session's growth between samples, so a session ending takes nothing away). Every
    coordinator samples the whole cluster, so take ``max by (node) (rate(...))``, not ``sum``.
    Chosen over a counter kept in Redis: that needs every worker to write a shared key (one more
    write per poll, one more key in the ACL of docs/security.md) for a number only metrics read.
    The app samples every ``SAMPLE_S`` seconds (``start``), so a session's last < SAMPLE_S
    seconds before it ends are not counted: the totals are a slight undercount, never an overcount.
"""

from __future__ import annotations

import logging
import threading
import time

from prometheus_client import CollectorRegistry, Counter, Histogram, Info, PlatformCollector, ProcessCollector
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

from lightnet import __version__
from lightnet.cluster.stats import ClusterSampler
from lightnet.jobs.store import TERMINAL, JobStore

log = logging.getLogger("lightnet.coordinator.metrics")
PHASE_BUCKETS = (0.01, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800)


# Per cluster node, summed over the live sessions: (the /v1/cluster field, metric name, help)
_NODE_GAUGES = (
    ("stream_length", "lightnet_node_stream_length", "bundles in a node's streams not yet answered"),
    ("pending", "lightnet_node_pending", "bundles delivered to a worker, not acknowledged"),
    ("in_flight", "lightnet_node_in_flight", "bundles a node's live workers have taken, unfinished"),
    ("pending_cpu_seconds", "lightnet_node_pending_cpu_seconds",
     "CPU seconds of work in a node's streams: bundles not yet answered x its measured CPU seconds per bundle"))


# A scrape reads Redis at most once this often (its commands grow with sessions and jobs); scrapes
# in between get the same families. Jobs are counted over the newest MAX_COUNTED only.
CACHE_S = 1.0
MAX_COUNTED = 1000
# How often the app samples the cluster for the node counters between scrapes (a scrape every 15 s
# would miss a 5 s job's session entirely); one sample costs a few round trips per live session.
SAMPLE_S = 1.0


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
        gauges = [(field, GaugeMetricFamily(name, doc, labels=["node"])) for field, name, doc in _NODE_GAUGES]
        requests = CounterMetricFamily("lightnet_node_requests", "requests a node's cluster replicas served "
                                       "(as this coordinator's samples saw them)", labels=["node"])
        bundles = CounterMetricFamily("lightnet_node_bundles", "bundles a node's cluster replicas served "
                                      "(as this coordinator's samples saw them)", labels=["node"])
        jobs = GaugeMetricFamily("lightnet_jobs", "jobs by state", labels=["state"])
        workers = GaugeMetricFamily("lightnet_workers", "live workers by kind", labels=["kind"])
        try:
            snap = self.sampler.snapshot()
            counts = self.store.counts(MAX_COUNTED)
        except Exception as exc:  # noqa: BLE001 - a scrape while Redis is down still answers
            log.warning("metrics: %s", exc)
            snap, counts = None, None
        if snap is not None:
            per_node: dict[str, dict[str, float]] = {}
            for s in snap["sessions"]:
                for n in s["nodes"]:
                    acc = per_node.setdefault(n["name"], {f: 0 for f, _ in gauges})
                    for f, _ in gauges:
                        acc[f] += n[f]   # counts are ints; pending_cpu_seconds is a float
            for name, acc in sorted(per_node.items()):
                for f, family in gauges:
                    family.add_metric([name], acc[f])
            for st, c in counts.items():
                jobs.add_metric([st], c)
            for kind, ids in snap["workers"].items():
                workers.add_metric([kind], len(ids))
            yield from (family for _, family in gauges)
            yield from (jobs, workers)
        # the counters answer even while Redis does not: they are this process's
        for name, (req, bun) in sorted(self.sampler.node_totals().items()):
            requests.add_metric([name], req)
            bundles.add_metric([name], bun)
        yield from (requests, bundles)


class Metrics:
    """A registry per app (tests run several apps in one process): the cluster's gauges, this
    process's counters, job timings, build info and the process collector."""

    def __init__(self, sampler: ClusterSampler, store: JobStore):
        self.sampler = sampler
        self.registry = CollectorRegistry()
        self.registry.register(_ClusterCollector(sampler, store))
        ProcessCollector(registry=self.registry)    # process_cpu_seconds_total, resident memory, fds
        PlatformCollector(registry=self.registry)   # python_info
        Info("lightnet_build", "the lightnet this coordinator runs", registry=self.registry).info(
            {"version": __version__})
        self.phase = Histogram("lightnet_job_phase_seconds", "job phase durations (this coordinator's jobs)",
                               ["phase"], buckets=PHASE_BUCKETS, registry=self.registry)
        self.job = Histogram("lightnet_job_seconds", "POST-to-done time of jobs this coordinator finished",
                             buckets=PHASE_BUCKETS, registry=self.registry)
        self.submitted = Counter("lightnet_jobs_submitted", "jobs queued through this coordinator",
                                 registry=self.registry)
        self.finished = Counter("lightnet_jobs_finished", "jobs this coordinator ended, by final state",
                                ["state"], registry=self.registry)
        for st in TERMINAL:   # every state's series from the start: rate() needs the 0 before the 1
            self.finished.labels(st)
        self.tiles = Counter("lightnet_tiles", "tiles this coordinator's jobs rendered and stored",
                             registry=self.registry)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- what the job store and runner tell (JobStore.observer, JobRunner hooks) -----------------

    def observe(self, what: str, value: str) -> None:
        """A ``JobStore.observer``: ("submitted", id), ("state", state), ("tile", id)."""
        if what == "submitted":
            self.submitted.inc()
        elif what == "state" and value in TERMINAL:
            self.finished.labels(value).inc()
        elif what == "tile":
            self.tiles.inc()

    def on_phase(self, name: str, seconds: float) -> None:
        self.phase.labels(name).observe(seconds)

    def on_done(self, job: dict | None) -> None:
        if job and job.get("finished") and job.get("created"):
            self.job.observe(max(0.0, job["finished"] - job["created"]))

    # -- sampling between scrapes ------------------------------------------------------------------

    def start(self, period: float = SAMPLE_S) -> "Metrics":
        """Sample the cluster every ``period`` seconds in a daemon thread (the node counters)."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._sample, args=(period,), name="metrics-sampler", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def _sample(self, period: float) -> None:
        warned = False
        while not self._stop.wait(period):
            try:
                self.sampler.snapshot()
                warned = False
            except Exception as exc:  # noqa: BLE001 - Redis away: the next sample tries again
                if not warned:
                    log.warning("metrics sampling: %s", exc)
                    warned = True
