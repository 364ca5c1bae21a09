"""``lightnet serve renderer``: pulls tiles from a session's tile stream and renders them.

The renderer is the embedded one, unchanged: it gets a network whose cluster nodes are proxies
(through the builder's make_node hook) and calls its root node as it always does.
"""

from __future__ import annotations

import logging
import threading
import time

from ..distribution.overlap import Gate
from ..distribution.placement import ClusterPlacement
from ..distribution.worker import Delivery, StreamWorker
from ..errors import ClusterError
from ..render import Renderer
from .base import WorkerSession, ServiceWorker
from .tile_wire import decode_tile_request, encode_tile_result

log = logging.getLogger("lightnet.renderer")

OVERLAP = 2   # tiles in progress per renderer thread when the network has remote nodes


class RendererSession(WorkerSession):
    """Renders the tiles of one session once its lighting is ready."""

    def __init__(self, worker: "RendererWorker", rec):
        super().__init__(worker, rec)
        self.stream_worker: StreamWorker | None = None
        self.network = None
        self.renderer = None
        self.gate: Gate | None = None
        self._thread = threading.Thread(target=self._start, name=f"renderer-{rec.session}", daemon=True)
        self._thread.start()

    def _start(self) -> None:
        try:
            r, k = self.worker.r, self.keys
            while not self.stop.is_set() and r.hget(k.state, "lighting") != b"ready":
                self.stop.wait(0.02)
            if self.stop.is_set():
                return
            t0 = time.perf_counter()
            scene = self.scene()
            roots = list(self.manifest.nodes) if self.settings.aovs else [self.manifest.output]
            threads = self.worker.threads or self.settings.threads
            # OVERLAP tiles per thread, computing on at most `threads` at once: a tile waiting for
            # remote lighting gives its token to one that traces camera rays (overlap.py).
            self.gate = Gate(threads)
            placement = ClusterPlacement(scene, self.manifest, k, self.channel(), self.options, roots=roots,
                                         gate=self.gate)
            self.network = placement.build(memo=self.settings.aovs, seed=self.settings.seed)
            self.network.setup()
            self.renderer = Renderer(scene, self.network, self.settings)
            tiles_at_once = threads * OVERLAP if placement.proxies else threads
            self.stream_worker = StreamWorker(
                r, self.worker.id, lambda: [k.tiles], self._tile, k.dead, threads=tiles_at_once, prefetch=0,
                idle_ms=self.options.idle_ms, max_deliveries=self.options.max_deliveries, name="renderer",
                session_key=k.record).start()
            self.report_ready(f"renderer:{self.worker.id}", {"scene_seconds": self.scene_seconds,
                                                             "setup_seconds": time.perf_counter() - t0,
                                                             "threads": threads})
        except Exception as exc:
            log.exception("renderer setup failed")
            self.report_failed(f"renderer:{self.worker.id}", exc)

    def _tile(self, d: Delivery):
        cam = self.renderer.scene.camera
        frame, tile = decode_tile_request(d.fields, cam.width, cam.height)
        with self.gate.hold():
            res = self.renderer.render_tile(tile)
        return self.keys.tile_results, encode_tile_result(res, frame, self.rec.network, self.worker.id)

    def leave(self) -> None:
        self.stop.set()
        if self._channel is not None:
            self._channel.fail_all(ClusterError(f"session {self.rec.session} ended"))
        if self.stream_worker is not None:
            self.stream_worker.stop(wait=False)
        super().leave()  # closes the channel: tile threads waiting on replies wake with an error
        if self.network is not None:
            self.network.close()


class RendererWorker(ServiceWorker):
    """A process (or, inside the coordinator, a thread) that renders tiles of any session."""

    kind = "renderer"

    def __init__(self, url: str, threads: int | None = None, **kw):
        super().__init__(url, **kw)
        self.threads = threads

    def join(self, rec) -> RendererSession:
        return RendererSession(self, rec)
