"""The life of a worker process: find sessions in Redis, join the ones it can serve, leave ended ones.

A worker outlives sessions and Redis outages: when Redis goes away it retries with backoff; when
it comes back empty (restarted without persistence) the sessions are gone and the worker leaves
them, ready for the next.
"""

from __future__ import annotations

import logging
import os
import random
import socket
import threading
import time
import uuid
from contextlib import suppress

from ..distribution.guard import live_call
from ..distribution.keys import SESSIONS, worker_alive
from ..distribution.link import Backoff, ConnectionErrors, connect, redact
from ..errors import ClusterError
from ..scene import load_scene
from . import session
from .scenestore import fetch_scene

log = logging.getLogger("lightnet.service")

# A listed session whose record has been gone this long lost its coordinator.
ORPHAN_GRACE_S = 10.0


class WorkerSession:
    """This worker's part in one session; subclasses add what they serve."""

    def __init__(self, worker: "ServiceWorker", rec: session.SessionRecord):
        self.worker = worker
        self.rec = rec
        self.keys = rec.keys()
        self.manifest = rec.parsed_manifest()
        self.options = rec.cluster_options()
        self.settings = rec.render_settings()
        self.stop = threading.Event()
        self._scene = None
        self._scene_lock = threading.Lock()
        self.scene_seconds = 0.0
        self._channel = None

    def scene(self):
        with self._scene_lock:
            if self._scene is None:
                t = time.perf_counter()
                pre = self.worker.preloaded_scene
                self._scene = pre if pre is not None else load_scene(fetch_scene(self.worker.r, self.rec.scene))
                self.scene_seconds = time.perf_counter() - t
            return self._scene

    def channel(self):
        from ..distribution.channel import Channel
        with self._scene_lock:
            if self._channel is None:
                self._channel = Channel(self.worker.r, self.keys, self.rec.network,
                                        caller=f"{self.worker.id}-{uuid.uuid4().hex[:4]}",
                                        reply_timeout=self.options.reply_timeout, max_bytes=self.options.max_bytes)
            return self._channel

    def report_ready(self, field: str, report: dict) -> None:
        """This worker's setup report under ``field`` of the session's ready hash (a sync point);
        written only while the session lives."""
        live_call(self.worker.r, self.keys.record, "hset", self.keys.ready, field,
                  session.ready_report({"worker": self.worker.id, **report}))

    def report_failed(self, field: str, exc: Exception) -> None:
        """Say why setup failed, so the coordinator stops waiting (best effort: the session may be gone)."""
        try:
            self.report_ready(field, {"error": f"{type(exc).__name__}: {exc}"})
        except Exception:  # noqa: BLE001
            pass

    def tick(self) -> None:
        """Called every poll while the session lives: claim, renew, start serving."""

    def leave(self) -> None:
        self.stop.set()
        if self._channel is not None:
            self._channel.close()


class ServiceWorker:
    """Base of the long-running services (``lightnet serve lightop | mux | renderer``)."""

    kind = "worker"

    def __init__(self, url: str, name: str | None = None, network: str | None = None, poll: float = 0.2,
                 session: str | None = None, scene=None, announce: bool = True):
        self.url = url
        self.r = connect(url)
        self.id = name or f"{self.kind}-{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:4]}"
        self.network = network
        self.only_session = session
        self.preloaded_scene = scene
        self.poll = poll
        self.announce = announce  # an in-process renderer is no service other coordinators may count on
        self.sessions: dict[str, WorkerSession] = {}
        self._ignored: set[str] = set()     # sessions whose record this worker cannot serve
        self._orphaned: dict[str, float] = {}  # listed sessions without a record, since when
        self.stopped = threading.Event()

    def join(self, rec: session.SessionRecord) -> WorkerSession:
        raise NotImplementedError

    def alive(self, worker_id: str) -> bool:
        try:
            return bool(self.r.exists(worker_alive("lightop", worker_id), worker_alive("mux", worker_id)))
        except ConnectionErrors:
            return True

    def run(self) -> None:
        """Serve until ``stop()``."""
        backoff = Backoff()
        log.info("%s %s: serving %s", self.kind, self.id, redact(self.url))
        while not self.stopped.is_set():
            try:
                self.step()
                backoff.reset()
            except Exception as exc:  # noqa: BLE001 - e.g. an OOM ResponseError: the service must stay up
                if isinstance(exc, ConnectionErrors):
                    log.warning("%s %s: Redis unreachable (%s); retrying", self.kind, self.id, exc)
                else:
                    log.exception("%s %s: step failed; retrying", self.kind, self.id)
                backoff.sleep(self.stopped)
                continue
            # Jitter: workers take turns claiming. A worker bound to one session polls fast only
            # until it has joined it.
            poll = 0.2 if self.only_session and self.only_session in self.sessions else self.poll
            self.stopped.wait(poll * (0.75 + random.random() / 2))
        for sid in list(self.sessions):
            self._leave(sid)
        if self.announce:
            # gone now, not in 3 s: coordinators must not wait for a renderer that left
            with suppress(*ConnectionErrors, OSError):
                self.r.delete(worker_alive(self.kind, self.id))

    def step(self) -> None:
        # One round trip for the poll (it runs five times a second in every worker, frame or not).
        joined = list(self.sessions)
        p = self.r.pipeline(transaction=False)
        if self.announce:
            p.set(worker_alive(self.kind, self.id), "1", px=3000)
        p.hgetall(SESSIONS)
        for sid in joined:
            p.exists(self.sessions[sid].keys.record)
        got = p.execute()[1 if self.announce else 0:]
        listed = {k.decode(): v.decode() for k, v in got[0].items()}
        self._ignored &= set(listed)
        for sid, alive in zip(joined, got[1:]):
            if sid not in listed or not alive:
                self._leave(sid)
        for sid, net in listed.items():
            if (self.only_session and sid != self.only_session) or (self.network and net != self.network):
                continue
            j = self.sessions.get(sid)
            if j is None:
                if sid in self._ignored:
                    continue
                try:
                    rec = session.read(self.r, sid)
                except ClusterError as exc:
                    log.warning("%s %s: ignoring session: %s", self.kind, self.id, exc)
                    self._ignored.add(sid)
                    continue
                if rec is None:
                    # Listed but without its record: the record outlives its coordinator only by its
                    # TTL, and a session is listed after its record is written, so the coordinator
                    # died. Someone must remove what it left; any worker may, ending is idempotent.
                    first = self._orphaned.setdefault(sid, time.monotonic())
                    if time.monotonic() - first > ORPHAN_GRACE_S:
                        log.warning("%s %s: session %s lost its coordinator; removing its keys",
                                    self.kind, self.id, sid)
                        session.end(self.r, sid)
                        self._orphaned.pop(sid, None)
                    continue
                self._orphaned.pop(sid, None)
                j = self.sessions[sid] = self.join(rec)
            j.tick()

    def _leave(self, sid: str) -> None:
        j = self.sessions.pop(sid)
        log.info("%s %s: leaving session %s", self.kind, self.id, sid)
        try:
            j.leave()
        except Exception:
            log.exception("leaving %s", sid)

    def stop(self) -> None:
        self.stopped.set()
