"""``lightnet serve renderer``: pulls tiles from a session's tile stream and renders them.

The renderer is the embedded one, unchanged: it gets a network whose cluster nodes are proxies
(through the builder's make_node hook) and calls its root node as it always does.
"""

from __future__ import annotations

import logging
import threading
import time

import msgpack
import numpy as np

from ..distribution.codec import Header, encode
from ..distribution.integrity import IntegrityError, sign, verify
from ..distribution.guard import live_call
from ..distribution.overlap import Gate
from ..distribution.placement import ClusterPlacement
from ..distribution.worker import Delivery, PermanentError, StreamWorker
from ..errors import ClusterError
from ..render import Renderer, Tile
from . import session as S
from .base import Joined, ServiceWorker

log = logging.getLogger("lightnet.renderer")

OVERLAP = 2   # tiles in progress per renderer thread when the network has remote nodes


def encode_tile(frame: int, tile: Tile) -> bytes:
    return sign(msgpack.packb([frame, tile.index, tile.x0, tile.y0, tile.x1, tile.y1]))


def decode_tile(raw, width: int, height: int) -> tuple[int, Tile]:
    """A (frame, tile) from the stream, checked against the camera."""
    if not isinstance(raw, bytes) or len(raw) > 320:
        raise PermanentError("tile: expected a short msgpack array")
    try:
        raw = bytes(verify(raw, "tile"))
    except IntegrityError as exc:
        raise PermanentError(str(exc)) from None
    try:
        v = msgpack.unpackb(raw, max_array_len=8, max_map_len=0, max_str_len=0, max_bin_len=0)
    except Exception as exc:
        raise PermanentError(f"tile: not msgpack ({exc})") from None
    if not (isinstance(v, list) and len(v) == 6 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
        raise PermanentError("tile: expected [frame, index, x0, y0, x1, y1] integers")
    frame, i, x0, y0, x1, y1 = v
    if not (frame >= 0 and i >= 0 and 0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise PermanentError(f"tile: {v} outside the {width}x{height} image")
    return frame, Tile(i, x0, y0, x1, y1)


class RendererSession(Joined):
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
            live_call(r, k.record, "hset", k.ready, f"renderer:{self.worker.id}",
                   S.ready_report({"worker": self.worker.id, "scene_seconds": self.scene_seconds,
                               "setup_seconds": time.perf_counter() - t0, "threads": threads}))
        except Exception as exc:
            log.exception("renderer setup failed")
            try:
                live_call(self.worker.r, self.keys.record, "hset", self.keys.ready, f"renderer:{self.worker.id}",
                                   S.ready_report({"worker": self.worker.id, "error": f"{type(exc).__name__}: {exc}"}))
            except Exception:
                pass

    def _tile(self, d: Delivery):
        cam = self.renderer.scene.camera
        frame, tile = decode_tile(d.fields.get(b"t"), cam.width, cam.height)
        with self.gate.hold():
            res = self.renderer.render_tile(tile)
        arrays = {"rgb": res.rgb, **{f"aov:{name}": np.asarray(v) for name, v in res.aovs.items()}}
        meta = {"frame": frame, "index": tile.index, "camera_rays": res.camera_rays, "requests": res.requests,
                "seconds": res.seconds, "worker": self.worker.id}
        return self.keys.tile_results, encode(Header("data", self.rec.network, "renderer", f"tile:{tile.index}"),
                                               arrays, meta)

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
