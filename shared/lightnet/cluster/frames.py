"""The frame protocol: one frame of one manifest on the cluster.

  session setup   connect, publish the network with the scene's content hash (a job's scene is
                  stored already; a scene file the CLI gives is stored once, here)
  sync point 1    every cluster replica has parsed the scene and finished setup (photons shot,
                  fanned out over the replicas and merged)
  sync point 2    a renderer has built its network and set up its local nodes
  render frame    tiles go out on the tile stream, results come back and are assembled

If no renderer service is running, the coordinator renders in-process with the same renderer
worker. Redis losing the session (a restart without persistence) fails the frame with a clear
ClusterError; workers survive it and serve the next session.

The core writes nothing on stderr by default: notices go to the log (and ``report["notices"]``);
the CLI (``render_on_cluster``) asks for ``stderr_notice`` and ``stderr_status``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
import time
from contextlib import suppress
from pathlib import Path
from typing import Callable

import numpy as np
import redis

from ..distribution.fanout import PROGRESS_EVERY_S
from ..distribution.keys import SessionKeys, worker_alive
from ..distribution.link import ConnectionErrors, cluster_epoch, connect, redact
from ..distribution.options import ClusterOptions
from ..distribution.placement import slot_key
from ..distribution.worker import dead_letter
from ..errors import ClusterError
from ..network.manifest import Manifest
from ..render import Renderer, RenderResult, RenderSettings, make_tiles
from ..render.renderer import TileResult
from . import auto_placement, session
from .renderer_worker import RendererWorker
from .scenestore import StoredScene, renew
from .tile_wire import BadTileResult, decode_tile_result, tile_request

log = logging.getLogger("lightnet.coordinator")
SESSION_TTL_MS = 10000  # the session record lives this long unless the coordinator's heartbeat renews it
NOTICE_AFTER_S = 3.0   # a node without a live worker this long is worth a notice
RENDERERS = "renderer"   # watched like a node while renderer services render the frame
SceneArg = StoredScene | str | os.PathLike   # what open() and render() take as the scene


def _what(n: str) -> str:
    if n == RENDERERS:
        return "the tiles (no renderer service is alive)"
    return n if n.startswith("group ") else f"node {n}"   # a group's label says "group" itself


def stderr_notice(msg: str) -> None:
    """The CLI's notice sink: one line on stderr (after the progress bar's line)."""
    sys.stderr.write(f"\nlightnet: warning: {msg}\n")
    sys.stderr.flush()


def stderr_status(msg: str) -> None:
    """The CLI's progress line while the frame is stalled: rewritten in place (``\\r``), as the
    progress bar is; the bar takes the line back when tiles come in again."""
    sys.stderr.write(f"\r[waiting] {msg}   ")
    sys.stderr.flush()


class _Heartbeat:
    """Keeps the session record alive; notices when Redis has lost it."""

    def __init__(self, r: redis.Redis, key: str, ttl_ms: int, on_failover: Callable[[], str | None] | None = None):
        self.r, self.key, self.ttl = r, key, ttl_ms
        self.lost: str | None = None
        self._down_since: float | None = None
        # On a Redis Cluster: run on_failover (session.after_failover) when the cluster's epoch moves
        self._on_failover = on_failover
        self._epoch = cluster_epoch(r)
        self.failovers = 0
        self._epoch_at = time.monotonic()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="session-heartbeat", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.wait(0.25):
            try:
                if not self.r.pexpire(self.key, self.ttl):
                    self.lost = "Redis lost the session (restarted or flushed?); the frame is abandoned"
                self._down_since = None
                if self._epoch is not None and time.monotonic() - self._epoch_at > 1.0:
                    self._watch_failover()
            except ConnectionErrors:
                self._down_since = self._down_since or time.monotonic()
                if time.monotonic() - self._down_since > 30:
                    self.lost = "Redis unreachable for 30s; the frame is abandoned"

    def _watch_failover(self) -> None:
        self._epoch_at = time.monotonic()
        epoch = cluster_epoch(self.r)
        if epoch is None or epoch == self._epoch:
            return
        log.warning("Redis Cluster failover (epoch %s -> %s) during session %s", self._epoch, epoch, self.key)
        self._epoch = epoch
        self.failovers += 1
        if self._on_failover is not None:
            self.lost = self.lost or self._on_failover()

    def check(self) -> None:
        if self.lost:
            raise ClusterError(self.lost)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(timeout=2)


class FrameDispatcher:
    """Publishes networks to a Redis cluster and renders frames on it.

    Each notice of a session (a node without a live worker, and so on) goes to ``report["notices"]``
    and to the log: a warning by default (a service's one record of it); given a ``notice`` sink
    (the CLI's stderr), to that sink and the log at INFO only, so logging's last-resort handler does
    not print it on stderr a second time where nothing configured logging."""

    def __init__(self, url: str, options: ClusterOptions | None = None, local_renderer: bool | None = None,
                 notice: Callable[[str], None] | None = None, status: Callable[[str], None] | None = None):
        self.url = url
        self.notice = notice or (lambda msg: None)
        self._notice_level = logging.INFO if notice else logging.WARNING
        self.status = status or (lambda msg: None)   # a progress line, if there is one (the CLI's)
        self.r = connect(url)
        self.options = options or ClusterOptions()
        self.options.check()
        self.local_renderer = local_renderer
        self.last_session: str | None = None
        self.last_report: dict = {}
        # (node, stage, done, total) as the replicas' fanned-out setup goes on; a session starts
        # with this one (a job runner sets its own on each session: ClusterSession.on_setup)
        self.setup_progress: Callable[[str, str, int, int], None] | None = None

    def reach(self) -> None:
        """ClusterError naming the server (never its password) unless Redis answers."""
        try:
            self.r.ping()
        except ConnectionErrors as exc:
            raise ClusterError(f"cannot reach Redis at {redact(self.url)}: {exc}") from None

    def store(self, scene_path: str | os.PathLike, scene=None) -> StoredScene:
        """``scene_path`` stored in this cluster's scene store (its files read and hashed once),
        with ``scene``, that file already loaded (else it is loaded here)."""
        self.reach()
        return StoredScene.upload(self.r, Path(scene_path), scene)

    def open(self, scene: SceneArg, manifest: Manifest, settings: RenderSettings,
             costs: dict | None = None) -> "ClusterSession":
        """Publish a session; frames can then be rendered in it until ``close()``.

        ``scene`` is a ``StoredScene`` (its hash is published as it is: no scene file is read or
        hashed) or the path of a scene file (stored and loaded once, in the session's setup).
        ``costs`` (node -> ``cost_model.NodeCost``): what ``placement: auto`` nodes are placed by
        (cluster/auto_placement.py); without it, the policy's default."""
        return ClusterSession(self, scene, manifest, settings, costs)

    def render(self, scene: SceneArg, manifest: Manifest, settings: RenderSettings,
               progress: Callable[[TileResult, int, int], None] | None = None) -> RenderResult:
        """One frame in a fresh session (``scene`` as for ``open``), with the paper's phase timings
        in ``result.phases``."""
        s = self.open(scene, manifest, settings)
        try:
            s.wait_ready()
            result = s.render_frame(progress)
            result.phases = {**s.phases, "render frame": result.seconds}
            self.last_report = s.report
            return result
        finally:
            s.close()


class ClusterSession:
    """One published network: synchronization points, frames, teardown."""

    def __init__(self, coord: FrameDispatcher, scene: SceneArg, manifest: Manifest, settings: RenderSettings,
                 costs: dict | None = None):
        t0 = time.perf_counter()
        self.coord, self.r, self.options = coord, coord.r, coord.options
        coord.reach()
        if isinstance(scene, StoredScene):
            renew(self.r, scene.digest)  # the workers fetch it by this hash: it must outlive the session
            self.stored = scene
        else:
            self.stored = StoredScene.upload(self.r, Path(scene))
        # placement: auto, resolved for the lightop workers connected now: the session publishes the
        # concrete manifest (``chosen``: what each auto node got; {} without auto nodes)
        self.chosen: dict = {}
        if auto_placement.auto_nodes(manifest):
            manifest, self.chosen = auto_placement.resolve(manifest, costs or {}, self._lightop_workers())
        self.scene, self.manifest, self.settings = self.stored.scene, manifest, settings
        self.sid = session.new_session_id(manifest.name)
        coord.last_session = self.sid
        self.keys = SessionKeys(self.sid)
        rec = session.make_record(self.sid, manifest, self.stored.digest, settings, self.options)
        session.publish(self.r, rec, manifest, SESSION_TTL_MS)
        self.beat = _Heartbeat(self.r, self.keys.record, SESSION_TTL_MS,   # on_failover: Redis Cluster only
                               lambda: session.after_failover(self.r, self.keys, manifest, bool(settings.aovs)))
        self.local: RendererWorker | None = None
        self.frames = 0
        self.phases: dict[str, float] = {"session setup": time.perf_counter() - t0}
        self.report: dict = {"session": self.sid, "notices": [], "bad tile results": 0, "tiles redone": 0}
        if self.chosen:
            self.report["placement"] = auto_placement.as_record(self.chosen)
        self._node_slots = session.cluster_slots(manifest, self.options)
        self._unserved_since: dict[str, float] = {}
        self._noticed: dict[str, float] = {}
        self._status_at = 0.0
        self._watch_renderers = False
        self._next_watch = 0.0
        self._bad_reports: set[str] = set()
        self.on_setup = coord.setup_progress
        self._setup_seen: dict[str, tuple[int, int]] = {}   # node -> (round, done) last passed on
        self._setup_checked = 0.0

    def wait_ready(self) -> dict[str, float]:
        """Sync point 1 (every replica set up), then sync point 2 (a renderer ready)."""
        t1 = time.perf_counter()
        reports = self._wait_slots([f"{n}:{i}" for slots in self._node_slots.values() for n, i in slots])
        self.phases["scene parsing"] = max([v.get("scene_seconds", 0.0) for v in reports.values()] or [0.0])
        self.r.hset(self.keys.state, "lighting", "ready")
        self.phases["lighting setup"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        auto = self.coord.local_renderer is None
        use_local = not self._any_worker_alive("renderer") if auto else self.coord.local_renderer
        # Renderer services seen alive: wait for one as long as one stays alive (a large scene's
        # renderer setup outlasts any fixed grace, and rendering here too would set up the network
        # twice); if they all die first, render here. Chosen (local_renderer False): wait for one.
        rreports = None if use_local else self._wait_renderers(while_services_alive=auto)
        if rreports is None:
            self._start_local_renderer()
            rreports = self._wait_renderers()
        self.phases["renderer setup"] = time.perf_counter() - t2
        self.report.update(lighting=reports, renderers=rreports)
        return self.phases

    def abort(self, reason: str) -> None:
        """Make the waits and the frame of this session stop with ClusterError(reason) (any thread)."""
        self.beat.lost = reason

    def close(self) -> None:
        self.beat.stop()
        if self.local is not None:
            self.local.stop()
        with suppress(redis.RedisError):
            session.end(self.r, self.sid)

    def _start_local_renderer(self) -> None:
        self.local = RendererWorker(self.coord.url, name=f"local-renderer-{os.getpid()}-{self.sid[-4:]}",
                                    session=self.sid, scene=self.scene, threads=self.settings.threads,
                                    poll=0.02, announce=False)
        threading.Thread(target=self.local.run, name="local-renderer", daemon=True).start()

    def _wait_slots(self, slots: list[str]) -> dict:
        """Sync point 1: the setup reports of every cluster slot in ``slots``, once all are in."""
        start = next_worker_check = time.monotonic()
        short_since: tuple[frozenset, float] | None = None   # (the missing slots, since when) while short
        for ready in self._setup_reports("lighting", lambda k: k in slots):
            missing = [s for s in slots if s not in ready]
            self._pass_setup_progress(final=not missing)
            if not missing:
                return {s: ready[s] for s in slots}
            if time.monotonic() >= next_worker_check:
                short = self._short_of_workers(ready)
                now = time.monotonic()
                if short is None:
                    short_since = None
                elif short_since is None or short_since[0] != frozenset(missing):
                    short_since = (frozenset(missing), now)
                elif now - short_since[1] >= self._short_grace(short):
                    # More replicas than workers: every worker connected holds a replica and is
                    # set up; the others wait for workers that may never come. Render with these
                    # (the mux skips replicas nobody holds; a worker joining later serves one more).
                    for label, (have, want) in short.items():
                        self._say(f"{_what(label)}: {have} of {want} replicas have a worker; rendering with "
                                  f"{have} (start more `lightnet serve lightop` workers for all {want})")
                        self.report.setdefault("replicas", {})[label] = {"replicas_alive": have, "replicas": want}
                    return {s: ready[s] for s in slots if s in ready}
                # With no lightop worker connected at all, waiting the full setup timeout helps nobody.
                next_worker_check = time.monotonic() + 0.5
                if not self._any_worker_alive("lightop") and time.monotonic() - start > self.options.no_worker_timeout:
                    raise ClusterError(f"no lightop worker is connected to {redact(self.coord.url)} (waited "
                                       f"{self.options.no_worker_timeout:.0f}s); start `lightnet serve lightop` "
                                       f"for the nodes placed on the cluster: {', '.join(slots[:8])}")
            self._watch_workers()
            self._check_ready_deadline(start, "lighting", missing, "start more `lightnet serve lightop` workers?")

    def _pass_setup_progress(self, final: bool = False) -> None:
        """The replicas' setup progress (keys.setup_progress, fanout.py) to ``on_setup``, every
        PROGRESS_EVERY_S and once more when all are set up: what changed, node by node and round
        by round in order, each round's ``done`` only rising (several replicas write it)."""
        if self.on_setup is None or (not final and time.monotonic() - self._setup_checked < PROGRESS_EVERY_S):
            return
        self._setup_checked = time.monotonic()
        try:
            raw = self.r.hgetall(self.keys.setup_progress())
        except ConnectionErrors:
            return
        rounds = []
        for v in raw.values():
            try:
                d = json.loads(v)
                rounds.append((str(d["node"]), int(d["round"]), int(d["done"]), int(d["total"]), str(d["stage"])))
            except (ValueError, KeyError, TypeError):
                continue
        for node, rnd, done, total, stage in sorted(rounds):
            if (rnd, done) > self._setup_seen.get(node, (-1, -1)):
                self._setup_seen[node] = (rnd, done)
                try:
                    self.on_setup(node, stage, done, total)
                except ConnectionErrors:   # a job event not written: the next check says more
                    pass

    def _short_of_workers(self, ready: dict) -> dict[str, tuple[int, int]] | None:
        """``{node or group label: (replicas set up, replicas asked)}`` when every cluster node has
        at least one replica set up and every replica not set up is held by no worker (so only a
        new worker could set it up); None otherwise (a setup in progress, a node with no replica
        yet, a mux service missing, Redis unreachable: the other waits handle those)."""
        nodes = self.manifest.nodes
        out = {}
        try:
            for label, slots in self._node_slots.items():
                by_replica: dict[int | str, list[str]] = {}
                for node, i in slots:
                    by_replica.setdefault(i, []).append(node)
                done = [i for i, members in by_replica.items() if all(f"{m}:{i}" in ready for m in members)]
                if not done:
                    return None
                # A sharded map renders only with every shard (its cells hold different photons): a
                # shard with no replica set up keeps the frame waiting (and failing with a message).
                shards = max(nodes[m].shards for ms in by_replica.values() for m in ms)
                if shards > 1 and {i % shards for i in done if isinstance(i, int)} != set(range(shards)):
                    return None
                waiting = [i for i in by_replica if i not in done]
                if any(i == "mux" for i in waiting):
                    return None
                if waiting and self.r.exists(*{slot_key(self.keys, nodes[by_replica[i][0]], i) for i in waiting}):
                    return None   # a worker holds one of them: its setup is under way
                if waiting:
                    out[label] = (len(done), len(by_replica))
        except ConnectionErrors:
            return None
        return out or None

    def _short_grace(self, short: dict[str, tuple[int, int]]) -> float:
        """How long the replicas may stay short before the frame goes on without them: a few
        seconds when every live lightop worker already holds one (no worker is left to claim
        another), ``no_worker_timeout`` while more are alive (one may still be on its way)."""
        try:
            live = sum(1 for _ in self.r.scan_iter(match=worker_alive("lightop", "*"), count=1000))
        except ConnectionErrors:
            live = 0
        if live > min(have for have, _ in short.values()):
            return self.options.no_worker_timeout
        return min(NOTICE_AFTER_S, self.options.no_worker_timeout / 2)

    def _wait_renderers(self, while_services_alive: bool = False) -> dict | None:
        """Sync point 2: the setup reports of the renderers ready, once there is one; with
        ``while_services_alive``, None as soon as no renderer service is alive."""
        start = next_alive_check = time.monotonic()
        for ready in self._setup_reports("renderer", lambda k: k.startswith("renderer:")):
            if ready:
                return ready
            if while_services_alive and time.monotonic() >= next_alive_check:
                next_alive_check = time.monotonic() + 0.5
                if not self._any_worker_alive("renderer"):
                    return None
            self._check_ready_deadline(start, "renderer", ["a renderer"], "start `lightnet serve renderer`")

    def _setup_reports(self, what: str, wanted: Callable[[str], bool]):
        """Every 10 ms, the setup reports in the ready hash whose field ``wanted`` accepts; raises
        ClusterError when the session is lost or one of them says its setup failed."""
        while True:
            self.beat.check()
            try:
                raw = self.r.hgetall(self.keys.ready)
                ready = {k.decode(): session.read_ready(k.decode(), v) for k, v in raw.items()}
            except ConnectionErrors:
                ready = {}
            for k, why in ready.items():
                if isinstance(why, str) and k not in self._bad_reports:
                    self._bad_reports.add(k)
                    log.warning("ignoring setup report %s: %s", k, why)
            ready = {k: v for k, v in ready.items() if isinstance(v, dict) and wanted(k)}
            errors = {k: v["error"] for k, v in ready.items() if "error" in v}
            if errors:
                raise ClusterError(f"{what} setup failed: " + "; ".join(f"{k}: {e}" for k, e in errors.items()))
            yield ready
            time.sleep(0.01)

    def _check_ready_deadline(self, start: float, what: str, missing: list[str], hint: str) -> None:
        timeout = self.options.ready_timeout
        if time.monotonic() > start + timeout:
            raise ClusterError(f"waited {timeout:.0f}s for {what} setup; not ready: {', '.join(missing[:8])} ({hint})")

    def _lightop_workers(self) -> int:
        """How many lightop workers are alive now (0 while Redis is unreachable)."""
        try:
            return sum(1 for _ in self.r.scan_iter(match=worker_alive("lightop", "*"), count=1000))
        except ConnectionErrors:
            return 0

    def _any_worker_alive(self, kind: str) -> bool:
        """Whether a worker of ``kind`` (lightop, renderer) is alive; yes while Redis is unreachable:
        Redis trouble is reported by the heartbeat, not as "no workers"."""
        try:
            return any(True for _ in self.r.scan_iter(match=worker_alive(kind, "*"), count=1000))
        except ConnectionErrors:
            return True

    def _say(self, msg: str) -> None:
        self.report["notices"].append(msg)
        log.log(self.coord._notice_level, "%s", msg)
        try:
            self.coord.notice(msg)
        except Exception:  # noqa: BLE001 - a broken sink must not end the frame
            log.exception("notice callback failed")

    def _watch_workers(self) -> None:
        """Say so when no live worker holds any replica of a cluster node, and give up after
        ``no_worker_timeout`` unless one returns (a spare, a restarted worker)."""
        now = time.monotonic()
        if now < self._next_watch:
            return
        self._next_watch = now + 0.5
        unserved = self._unserved()
        if unserved is None:
            return  # the heartbeat reports Redis trouble
        self._served_again(unserved)
        limit = self.options.no_worker_timeout
        for n in unserved:
            since = self._unserved_since.setdefault(n, now)
            waited = now - since
            service = ("`lightnet serve mux`" if n.endswith("(mux service)") else
                       "`lightnet serve renderer`" if n == RENDERERS else "`lightnet serve lightop`")
            if waited > limit:
                raise ClusterError(f"no live worker has served {_what(n)} for {waited:.0f}s (no_worker_timeout "
                                   f"{limit:g}s); the frame is abandoned: start {service} "
                                   f"workers{'' if n == RENDERERS else ' that serve ' + n}")
            if waited < min(NOTICE_AFTER_S, limit / 2):
                continue
            if n == RENDERERS and self.coord.local_renderer is None:
                # Renderer services were chosen only because they were there: render here instead
                # (the tiles the dead ones held are reclaimed after idle_ms).
                self._say("no renderer service is alive any more; rendering the remaining tiles in this process")
                self._start_local_renderer()
                del self._unserved_since[n]
                continue
            last = self._noticed.get(n)
            if last is None or now - last >= 30.0:
                self._noticed[n] = now
                self._say(f"no live worker serves {_what(n)} (for {waited:.0f}s); the frame fails in "
                          f"{limit - waited:.0f}s unless one returns (start {service})")
            if now - self._status_at >= 1.0:
                self._status_at = now
                try:
                    self.coord.status(f"no live worker serves {_what(n)}: {waited:.0f}s, the frame fails in "
                                      f"{limit - waited:.0f}s")
                except Exception:  # noqa: BLE001 - a broken sink must not end the frame
                    log.exception("status callback failed")

    def _unserved(self) -> list[str] | None:
        """The cluster nodes no live worker serves now (and RENDERERS, while renderer services
        render the frame and none is alive); None while Redis is unreachable."""
        try:
            nodes = self.manifest.nodes
            unserved = []
            for n, slots in self._node_slots.items():
                if not self.r.exists(*{slot_key(self.keys, nodes[node], i) for node, i in slots}):
                    unserved.append(n)
                else:
                    unserved += self._unserved_shards(n, slots)
        except ConnectionErrors:
            return None
        if self._watch_renderers and self.local is None and not self._any_worker_alive("renderer"):
            unserved.append(RENDERERS)
        return unserved

    def _unserved_shards(self, label: str, slots: list) -> list[str]:
        """``"NODE shard j (NODE:i, ...)"`` for each shard of a sharded map none of whose replica
        slots (i with i % shards == j) a live worker holds: its cells' photons are nowhere, so the
        lookups that need them wait, though other shards of the node live."""
        nodes = self.manifest.nodes
        shards = max(nodes[node].shards for node, _ in slots)
        if shards <= 1:
            return []
        by_shard: dict[int, dict[str, str]] = {}   # shard -> slot key -> "node:replica"
        for node, i in slots:
            if isinstance(i, int):
                by_shard.setdefault(i % shards, {})[slot_key(self.keys, nodes[node], i)] = f"{node}:{i}"
        return [f"{label} shard {j} ({', '.join(sorted(held.values()))})" for j, held in sorted(by_shard.items())
                if not self.r.exists(*held)]

    def _served_again(self, unserved: list[str]) -> None:
        """Forget the nodes that were unserved and are not any more; say so for those noticed."""
        for n in list(self._unserved_since):
            if n not in unserved:
                del self._unserved_since[n]
                if self._noticed.pop(n, None) is not None:
                    self._say(f"a worker serves {_what(n)} again; going on")

    def render_frame(self, progress: Callable[[TileResult, int, int], None] | None = None,
                     only: set[int] | None = None, assemble: bool = True) -> RenderResult:
        """Dispatch every tile (or the tiles whose index is in ``only``: a job resumed after its
        coordinator died), assemble the results (each tile once), return the frame.

        ``progress(tile_result, done, total)`` is called once per tile. With ``assemble=False`` it is
        the only sink: no full-frame image or AOV array is kept, and the result has ``image`` None
        and ``aovs`` empty (its timing, sample, ray and request counts are the frame's); a job
        stores each tile and builds its image from the stored tiles."""
        if not assemble and progress is None:
            raise ValueError("render_frame(assemble=False) needs a progress callback: the tiles would be lost")
        frame = self.frames
        self.frames += 1
        r, options, keys, scene, settings = self.r, self.options, self.keys, self.scene, self.settings
        cam = scene.camera
        tiles = [t for t in make_tiles(cam.width, cam.height, settings.tile_size) if only is None or t.index in only]
        p = r.pipeline(transaction=False)
        for t in tiles:
            p.xadd(keys.tiles, tile_request(frame, t))
        # Only a dead letter of an entry this frame wrote can fail it: anyone who can write to the
        # Redis can add garbage to the tile stream, and the renderer dead-letters that and goes on.
        self._issued = set(p.execute())
        image = np.zeros((cam.height, cam.width, 3)) if assemble else None
        aovs: dict[str, np.ndarray] = {}
        done: set[int] = set()
        rays = requests = 0
        last, dead_last = b"0-0", b"0-0"
        t0 = last_progress = time.monotonic()
        by_index = {t.index: t for t in tiles}
        aov_names = set(self.manifest.nodes)
        redone: dict[int, int] = {}
        self._watch_renderers = True
        while len(done) < len(tiles):
            self.beat.check()
            self._watch_workers()
            try:
                resp = r.xread({keys.tile_results: last}, count=64, block=200)
            except ConnectionErrors:
                time.sleep(0.1)
                continue
            for _, entries in resp or ():
                for eid, fields in entries:
                    last = eid
                    try:
                        res = decode_tile_result(fields.get(b"b"), frame, by_index, self.manifest.name, aov_names,
                                                 options.max_bytes)
                    except BadTileResult as exc:
                        self._bad_tile_result(eid, fields, exc, frame, done, redone, by_index)
                        continue
                    if res is None:
                        continue  # a late duplicate from an earlier frame
                    idx = res.tile.index
                    if idx in done:
                        continue  # a tile redone after its renderer died
                    done.add(idx)
                    if image is not None:
                        Renderer.place(image, aovs, res)
                    rays += res.camera_rays
                    requests += res.requests
                    last_progress = time.monotonic()
                    if progress:
                        progress(res, len(done), len(tiles))
            if resp:
                with suppress(redis.RedisError):
                    r.xtrim(keys.tile_results, minid=last, approximate=False)
            dead_last = self._check_dead(dead_last)
            if time.monotonic() - last_progress > options.reply_timeout:
                lost = (f"; {self.beat.failovers} Redis Cluster failover(s) during the frame: Redis may have lost "
                        "writes it had acknowledged" if self.beat.failovers else "")
                raise ClusterError(f"no tile finished for {options.reply_timeout:.0f}s ({len(done)}/{len(tiles)} done){lost}")
        if self._noticed:
            # A returning worker can finish the frame between two throttled checks; the report
            # should still say that the node it left unserved came back. The frame is whole:
            # nothing else of the watch (a deadline, a local renderer) applies to it any more.
            unserved = self._unserved()
            if unserved is not None:
                self._served_again(unserved)
        secs = time.monotonic() - t0
        return RenderResult(image, aovs, secs, cam.width * cam.height * settings.spp, rays, requests)

    def _bad_tile_result(self, eid: bytes, fields: dict, exc: BadTileResult, frame: int, done: set[int],
                         redone: dict[int, int], tiles: dict) -> None:
        """Dead-letter an unusable tile result; hand its tile out again (a few times at most)."""
        keys, reason = self.keys, str(exc)
        self.report["bad tile results"] += 1
        log.warning("tile result %s dead-lettered: %s", eid, reason)
        entry = dead_letter(keys.tile_results, eid, reason, 1, "coordinator", fields.get(b"b", b""))
        i = exc.index
        again = i is not None and i not in done and redone.get(i, 0) < self.options.max_deliveries
        try:
            p = self.r.pipeline(transaction=False)
            p.xadd(keys.dead, entry, maxlen=1000, approximate=True)
            if again:
                p.xadd(keys.tiles, tile_request(frame, tiles[i]))
            added = p.execute()
        except redis.RedisError as err:
            log.warning("cannot dead-letter tile result %s: %s", eid, err)
            return
        if again:
            self._issued.add(added[-1])
            redone[i] = redone.get(i, 0) + 1
            self.report["tiles redone"] += 1
        elif i is not None and i not in done:
            # Its renderers keep producing something unusable: waiting longer would not help.
            raise ClusterError(f"tile {i}: {redone.get(i, 0) + 1} unusable results (last: {reason}); "
                               "the frame is abandoned")

    def _check_dead(self, last: bytes) -> bytes:
        keys = self.keys
        try:
            entries = self.r.xrange(keys.dead, min=b"(" + last if last != b"0-0" else "-", max="+", count=100)
        except (redis.RedisError, OSError):
            return last
        for eid, f in entries:
            last = eid
            if f.get(b"stream", b"").decode() != keys.tiles:
                continue
            if f.get(b"id") not in self._issued:  # not a tile of this frame: garbage, skipped
                self.report["bad tile requests"] = self.report.get("bad tile requests", 0) + 1
                log.warning("tile stream entry %s dead-lettered and skipped: %s", f.get(b"id"),
                            f.get(b"reason", b"").decode(errors="replace"))
                continue
            raise ClusterError(f"tile failed for good: {f.get(b'reason', b'').decode(errors='replace')}")
        return last


def render_on_cluster(url: str, scene, manifest: Manifest, settings: RenderSettings, scene_path: Path,
                      progress=None, options: ClusterOptions | None = None,
                      local_renderer: bool | None = None,
                      setup_progress: Callable[[str, str, int, int], None] | None = None) -> RenderResult:
    """Render one frame on the cluster at ``url`` (the ``lightnet render --cluster`` entry point):
    ``scene`` is ``scene_path`` already loaded; the file is stored once, then its hash published.
    Notices go to stderr (and the stall line too, with ``progress``); the replicas' setup progress
    to ``setup_progress(node, stage, done, total)``.

    Options default from the environment variable LIGHTNET_CLUSTER_OPTIONS (JSON), if set.
    """
    coord = FrameDispatcher(url, options or ClusterOptions.from_env(), local_renderer,
                            notice=stderr_notice, status=stderr_status if progress else None)
    coord.setup_progress = setup_progress
    t0 = time.perf_counter()
    stored = coord.store(scene_path, scene)
    upload = time.perf_counter() - t0
    result = coord.render(stored, manifest, settings, progress)
    # storing the scene is part of the session's setup, as when open() is given a path
    result.phases["session setup"] = result.phases.get("session setup", 0.0) + upload
    return result
