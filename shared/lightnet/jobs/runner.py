"""The part of a coordinator process that drives jobs: take queued ones, render them, keep leases.

``concurrency`` driver threads each take the first queued job (priority, then first come) and
render it with the coordinator core (one cluster session per job; tiles already stored by an
earlier coordinator are not rendered again). A maintenance thread renews the leases of the jobs
this process drives, aborts the ones cancelled elsewhere, and re-queues jobs whose coordinator died.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import socket
import threading
import time
import uuid
from contextlib import suppress
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import redis

from .. import __version__, logs
from ..distribution import keys
from ..distribution.link import connect, password_from_env, without_password
from ..distribution.options import ClusterOptions
from ..distribution.placement import cluster_nodes
from ..errors import ClusterError, LightnetError
from ..render import RenderSettings, make_tiles
from ..scene import load_scene
from ..cluster import auto_placement, cost_model
from ..cluster.frames import FrameDispatcher
from .images import assemble, write_final
from .limits import Limits
from .store import ACTIVE, JobStore, end_session
from ..cluster.scenestore import StoredScene, fetch_scene
from ..cluster.tile_wire import encode_stored_tile

log = logging.getLogger("lightnet.jobs")
GC_PERIOD_S = 600.0  # how often finished jobs' images are looked at for removal


@dataclass
class _Active:
    job: str
    session: object = None
    cancelled: bool = False
    lost: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)


class JobRunner:
    """Drives jobs from the queue in Redis at ``url``; ``start()`` then ``stop()``."""

    def __init__(self, url: str, data_dir: Path, concurrency: int = 2, lease_ms: int = 5000,
                 options: ClusterOptions | None = None, name: str | None = None,
                 render_threads: int | None = None, on_phase=None, on_done=None, limits: Limits | None = None):
        """``limits``: checked again on every job taken (its record in Redis may have been written by
        anyone who can write there); by default ``LIGHTNET_LIMITS``'s."""
        if concurrency < 1:
            raise LightnetError(f"concurrency: must be >= 1, got {concurrency}")
        self.r = connect(url)
        self.store = JobStore(self.r)
        self.data_dir = Path(data_dir)
        self.concurrency = concurrency
        self.render_threads = render_threads or os.cpu_count() or 1
        self._secrets = [p for p in (without_password(url)[1], password_from_env()) if p]
        self.lease_ms = lease_ms
        self.limits = limits if limits is not None else Limits.from_env()
        self.id = name or f"coordinator-{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:4]}"
        self.coord = FrameDispatcher(url, options)
        self.active: dict[str, _Active] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._threads: list[threading.Thread] = []
        self.on_phase = on_phase   # (phase, seconds) for metrics
        self.on_done = on_done     # (job dict) for metrics

    def start(self) -> "JobRunner":
        self._threads = [threading.Thread(target=self._maintain, name="jobs-maintain", daemon=True)]
        self._threads += [threading.Thread(target=self._drive_loop, name=f"jobs-driver-{i}", daemon=True)
                          for i in range(self.concurrency)]
        for t in self._threads:
            t.start()
        return self

    def wake(self) -> None:
        """A job was queued here: a free driver need not wait for its next poll."""
        self._wake.set()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        with self._lock:
            for a in self.active.values():
                if a.session is not None:
                    a.session.abort("the coordinator is shutting down")
        for t in self._threads:
            t.join(timeout=timeout)
        with suppress(redis.RedisError):
            self.r.delete(keys.worker_alive("coordinator", self.id))

    # -- threads ---------------------------------------------------------------------------------

    def _maintain(self) -> None:
        period = max(0.05, self.lease_ms / 5000)
        next_recover, next_gc = 0.0, time.monotonic() + 60
        while not self._stop.wait(period):
            try:
                self.r.set(keys.worker_alive("coordinator", self.id), "1", px=3000)
                with self._lock:
                    active = list(self.active.values())
                for a in active:
                    if not self.store.renew(a.job, self.id, self.lease_ms):
                        self._abort(a, lost=True, reason="lost the job's lease")
                    elif self.r.hget(keys.JobKeys(a.job).record, "state") in (b"cancelled", None):
                        self._abort(a, cancelled=True, reason="cancelled")
                if time.monotonic() >= next_recover:
                    next_recover = time.monotonic() + self.lease_ms / 2000
                    for jid in self.store.recover():
                        log.warning("job %s: its coordinator died; queued again", jid)
                        self._wake.set()
                if time.monotonic() >= next_gc:
                    next_gc = time.monotonic() + GC_PERIOD_S
                    self.collect_images()
            except redis.RedisError as exc:
                log.warning("job maintenance: %s", exc)

    def collect_images(self, min_age_s: float = 3600) -> list[str]:
        """Delete the image folders of jobs whose record is gone (expired, or Redis flushed), and the
        local copies of scenes no longer in the scene store, so the data volume does not fill up; a
        folder younger than ``min_age_s`` stays (another coordinator may be writing or reading it)."""
        gone = self._collect(self.data_dir / "jobs", min_age_s, lambda name: bool(self.r.exists(keys.JobKeys(name).record)))
        gone += self._collect(self.data_dir / "scenes", min_age_s,
                              lambda name: bool(self.r.exists(keys.scene(name))))
        return gone

    @staticmethod
    def _collect(root: Path, min_age_s: float, still_wanted) -> list[str]:
        gone: list[str] = []
        if not root.is_dir():
            return gone
        now = time.time()
        for d in root.iterdir():
            try:
                if d.is_dir() and now - d.stat().st_mtime > min_age_s and not still_wanted(d.name):
                    shutil.rmtree(d, ignore_errors=True)
                    gone.append(d.name)
            except OSError:
                continue
        return gone

    def _abort(self, a: _Active, reason: str, lost: bool = False, cancelled: bool = False) -> None:
        with a.lock:
            a.lost |= lost
            a.cancelled |= cancelled
            if a.session is not None:
                a.session.abort(reason)

    def _drive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                jid = self.store.claim(self.id, self.lease_ms)
            except redis.RedisError as exc:
                log.warning("claiming a job: %s", exc)
                jid = None
            if jid is None:
                self._wake.wait(0.2)
                self._wake.clear()
                continue
            a = _Active(jid)
            with self._lock:
                self.active[jid] = a
            try:
                with logs.bind(job=jid, worker=self.id):   # every line about this job names it (lightnet/logs.py)
                    try:
                        self._drive(a)
                    except Exception as exc:  # noqa: BLE001 - one bad job must not stop the driver
                        log.exception("job %s failed", jid)
                        self._fail(a, f"{type(exc).__name__}: {exc}")
            finally:
                with self._lock:
                    self.active.pop(jid, None)

    # -- one job ---------------------------------------------------------------------------------

    def _fail(self, a: _Active, reason: str) -> None:
        if a.lost:
            return
        for pw in self._secrets:  # a reason is shown to API users: no Redis password in it
            reason = reason.replace(pw, "***")
        with suppress(redis.RedisError):
            if self.store.set_state(a.job, "failed", owner=self.id, reason=reason[:2000],
                                    finished=repr(time.time())) == 1:
                self.store.finished(a.job)
            else:
                self.store.release(a.job, self.id)

    def _drive(self, a: _Active) -> None:
        st, jid, me = self.store, a.job, self.id
        h = st.raw(jid)
        if h is None:  # no record, or (with a cluster key) a forged one: not a job, out of the queue for good
            log.warning("job %s: no valid record; dropped from the queue", jid)
            st.drop(jid)
            return
        if h["state"] not in ACTIVE:
            st.release(jid, me)
            return
        spec = st.spec(h)
        self.limits.check_spec(spec)   # before any work: a LightnetError fails the job naming the limit
        old = h.get("session")
        if old:  # the session of a coordinator that died with this job: workers may leave it now
            end_session(self.r, old)
        t_start = time.time()
        # The one read of the job's scene here: its session publishes the job's hash as it is.
        scene = load_scene(fetch_scene(self.r, spec.scene, self.data_dir / "scenes"))
        self.limits.check_spec(spec, scene.camera.width, scene.camera.height)
        manifest = spec.parsed_manifest()
        settings = RenderSettings(spp=spec.spp, seed=spec.seed, tile_size=spec.tile_size,
                                  threads=self.render_threads, aovs=spec.aovs)
        tiles = make_tiles(scene.camera.width, scene.camera.height, settings.tile_size)
        done = st.tile_indices(jid)
        todo = {t.index for t in tiles} - done
        attempts = json.loads(h.get("attempts") or "[]")
        attempts.append({"coordinator": me, "started": t_start, "tiles_todo": len(todo)})
        fields = {"attempts": attempts, "tiles_total": str(len(tiles))}
        if not h.get("started"):
            fields["started"] = repr(t_start)
        if st.set_state(jid, "setup", owner=me, **fields) != 1:
            st.release(jid, me)
            return
        prior = self._stored_cost(jid, spec, record=not h.get("cost"))   # also what placement: auto follows
        st.event(jid, "attempt", {"coordinator": me, "tiles_todo": len(todo), "at": t_start})
        phases = json.loads(h.get("phases") or "{}")
        s = self.coord.open(StoredScene(spec.scene, scene), manifest, settings, costs=prior)
        if s.chosen:   # placement: auto, as chosen for this session (cluster/auto_placement.py)
            st.update(jid, chosen=auto_placement.as_record(s.chosen))
        logs.set_fields(session=s.sid)
        said = 0   # the session's notices already in the job's events
        names = [n["name"] for n in spec.nodes]
        try:
            with a.lock:
                a.session = s
                if a.cancelled or a.lost:
                    s.abort("cancelled" if a.cancelled else "lost the job's lease")
            self.r.hset(keys.SESSION_JOBS, s.sid, jid)
            st.update(jid, session=s.sid)
            self._phase(jid, phases, "session setup", s.phases["session setup"])
            # progress inside the nodes' setup (photons shot, cache rounds): `setup` events
            s.on_setup = lambda node, stage, done, total: st.event(
                jid, "setup", {"node": node, "stage": stage, "done": done, "total": total, "at": time.time()})
            s.wait_ready()
            said = self._notices(jid, s, said, names)   # e.g. fewer replicas than asked: said in the job's events
            for name in ("scene parsing", "lighting setup", "renderer setup"):
                if name in s.phases:
                    self._phase(jid, phases, name, s.phases[name])
            if st.set_state(jid, "rendering", owner=me, phases=phases) != 1:
                return
            network = manifest.name

            def stored(res, n, total):
                t = res.tile
                got = st.store_tile(jid, me, t.index, encode_stored_tile(res, network),
                                    {"index": t.index, "x0": t.x0, "y0": t.y0, "x1": t.x1, "y1": t.y1,
                                     "total": len(tiles), "seconds": round(res.seconds, 6), "coordinator": me})
                if got < 0:
                    s.abort("the job is no longer this coordinator's (cancelled or taken over)")
            # Each tile is stored as it comes; the image is assembled once, from the stored tiles.
            result = s.render_frame(stored, only=todo, assemble=False)
            self._phase(jid, phases, "render frame", result.seconds, add=True)
            stats: dict = {}
            requests = self._node_requests(s.sid, json.loads(h.get("requests") or "{}"), s.manifest, stats)
            cost = self._measured_cost(spec, s.manifest, stats)   # s.manifest: auto nodes as placed
        except ClusterError as exc:
            with suppress(redis.RedisError):   # what led to it before the failure, in the job's events
                said = self._notices(jid, s, said, names)
            if self._stop.is_set() and not a.cancelled:
                st.hand_back(jid, me)  # shutting down: queued again, another coordinator resumes it
                return
            if a.cancelled or a.lost:
                st.release(jid, me)   # our lease, if still ours; the running set, once it ended
                return
            now = st.raw(jid)
            if now is None or now["state"] == "cancelled":
                return
            self._fail(a, str(exc))
            return
        finally:
            with suppress(redis.RedisError):   # what the frame said after setup (a worker lost, ...)
                self._notices(jid, s, said, names, end=True)
            s.close()
            self.r.hdel(keys.SESSION_JOBS, s.sid)
        layers = [n["name"] for n in spec.nodes] if spec.aovs else []
        blobs = st.tiles(jid)
        missing = sorted({t.index for t in tiles} - set(blobs))
        if missing:  # never a finished image with black holes
            self._fail(a, f"tiles {missing[:10]} missing from the stored tiles after the frame")
            return
        image, aovs = assemble(blobs, scene.camera.width, scene.camera.height, layers)
        write_final(self.data_dir, jid, image, aovs, metadata=_exr_metadata(
            jid, spec, {**h, "started": h.get("started") or repr(t_start)}, phases))
        more = {"cost": cost} if cost else {}   # this frame's measured cost per node (cost_model.py)
        if st.set_state(jid, "done", owner=me, finished=repr(time.time()), phases=phases, requests=requests,
                        **more) == 1:
            st.finished(jid)
            if self.on_done:
                self.on_done(st.get(jid))
        else:
            st.release(jid, me)

    def _notices(self, jid: str, s, said: int, nodes: list[str], end: bool = False) -> int:
        """The session's notices from the ``said``-th on as the job's ``notice`` events (what GET
        /v1/jobs/ID/logs shows), each with this coordinator and, where the notice names a network
        node, the node and the workers whose setup reports hold its replicas; at the ``end``, the
        frame's unusable tile results too. Returns how many notices are said now."""
        notices = list(s.report.get("notices", []))
        workers: dict[str, set[str]] = {}
        for slot, rep in (s.report.get("lighting") or {}).items():
            if isinstance(rep, dict) and rep.get("worker"):
                workers.setdefault(str(slot).rsplit(":", 1)[0], set()).add(str(rep["worker"]))
        if end:
            bad = int(s.report.get("bad tile results", 0))
            if bad:
                notices.append(f"{bad} unusable tile results (dead-lettered), "
                               f"{int(s.report.get('tiles redone', 0))} tiles rendered again")
        for msg in notices[said:]:
            node = next((n for n in nodes if re.search(rf"\bnode {re.escape(n)}\b", msg)), None)
            self.store.event(jid, "notice", {"message": msg, "at": time.time(), "coordinator": self.id,
                                             "node": node, "workers": sorted(workers.get(node, ())) if node else []})
        return len(s.report.get("notices", []))

    def _phase(self, jid: str, phases: dict, name: str, seconds: float, add: bool = False) -> None:
        # A resumed job adds its render time to the first attempt's; setup phases are the latest.
        phases[name] = round(phases.get(name, 0.0) + seconds if add else seconds, 6)
        self.store.event(jid, "phase", {"name": name, "seconds": round(seconds, 6)})
        self.store.update(jid, phases=phases)
        if self.on_phase:
            self.on_phase(name, seconds)

    def _stored_cost(self, jid: str, spec, record: bool = True) -> dict:
        """The model an earlier job on the same scene and network left ({} if none); with
        ``record``, also the job's ``cost`` until its own frame's is in."""
        prior: dict = {}
        with suppress(redis.RedisError):
            prior = cost_model.load(self.r, spec.scene, cost_model.network_digest(spec.manifest, spec.placement))
            if prior and record:
                self.store.update(jid, cost=cost_model.as_record(prior))
        return prior

    def _measured_cost(self, spec, manifest, stats: dict) -> dict:
        """Each cluster node's cost measured in the frame just ended (from the session's stats
        hash), kept as the model of the job's scene and network; {} if none was measured."""
        measured = cost_model.node_costs(stats, manifest)
        if measured:
            with suppress(redis.RedisError):
                cost_model.save(self.r, spec.scene, cost_model.network_digest(spec.manifest, spec.placement), measured)
        return cost_model.as_record(measured)

    def _node_requests(self, sid: str, prev: dict, manifest, raw_out: dict | None = None) -> dict:
        """Requests each cluster node's replicas served in session ``sid`` (plus ``prev``, earlier attempts);
        ``raw_out`` gets the session's stats hash as read (for the cost model).

        Workers publish their counters every poll (0.2 s): wait for the first report made after
        the frame ended (at most 0.5 s, and only if the network has cluster nodes)."""
        out = dict(prev)
        slots = {f"{spec.name}:{i}" for spec in cluster_nodes(manifest) for i in range(spec.replicas)}
        if not slots:
            return out
        t_end, deadline = time.time(), time.monotonic() + 0.5
        while True:
            try:
                raw = self.r.hgetall(keys.SessionKeys(sid).stats)
            except redis.RedisError:
                return out
            entries = {k.decode(): _stat_entry(v) for k, v in raw.items()}
            fresh = {k for k, (at, _) in entries.items() if at >= t_end}
            if slots <= fresh or time.monotonic() > deadline:
                break
            time.sleep(0.02)
        if raw_out is not None:
            raw_out.update(raw)
        for k, (_, served) in entries.items():
            if k in slots:  # not a mux service's entry ("node:mux"): it counts again what it passes on
                node = k.rsplit(":", 1)[0]
                out[node] = out.get(node, 0) + served
        return out


def _stat_entry(v: bytes) -> tuple[float, int]:
    """A worker's stats entry as (when it was written, requests served); 0 for a number that is
    missing or malformed (workers write them)."""
    try:
        doc = json.loads(v)
    except (ValueError, TypeError):
        return 0.0, 0
    if not isinstance(doc, dict):
        return 0.0, 0
    return _number(doc.get("at")), int(_number(doc.get("requests")))


def _number(x) -> float:
    try:
        x = float(x)
    except (ValueError, TypeError, OverflowError):
        return 0.0
    return x if math.isfinite(x) else 0.0


def _exr_metadata(jid: str, spec, record: dict, phases: dict) -> dict:
    """What made a job's image, in its EXR header (``lightnet:job``, ``lightnet:spp``, ...), as
    ``lightnet render`` writes it (cli.exr_metadata) plus the job's id, name and times."""
    def iso(t: float) -> str:   # a string: an EXR float attribute is 32-bit, minutes off for a Unix time
        return datetime.fromtimestamp(t, timezone.utc).isoformat(timespec="milliseconds")

    meta = {"version": __version__, "job": jid, "network": spec.network, "spp": spec.spp, "seed": spec.seed,
            "created": iso(float(record["created"])), "finished": iso(time.time())}
    if record.get("started"):
        meta["started"] = iso(float(record["started"]))
    if spec.name:
        meta["name"] = spec.name
    meta.update({f"{k.replace(' ', '_')}_seconds": round(float(v), 6) for k, v in phases.items()})
    return meta
