"""The Renderer: samples the screen, follows camera paths through mirrors and glass, and asks the
lighting network for the light leaving every diffuse hit toward the camera.

It talks to lighting only through the LightOp facade, so the network may be in-process or remote.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..lighting.chains import follow_specular
from ..lighting.diagnostics import network_warnings
from ..sampling.stream_keys import stream_key
from .camera_kernels import camera_rays
from .filters import PixelFilter
from .tiles import Tile, make_tiles

DIM_FRESNEL = 8  # + specular depth (lighting/chains.py), past the pixel sample's dimensions
# Camera samples per pass of a tile: bounds memory (~100 bytes per sample per array) at any spp.
MAX_PASS_SAMPLES = 65536


@dataclass
class RenderSettings:
    spp: int = 16
    seed: int = 0
    tile_size: int = 32
    threads: int = field(default_factory=lambda: os.cpu_count() or 1)
    aovs: bool = False


@dataclass
class TileResult:
    tile: Tile
    rgb: np.ndarray                      # (h, w, 3) float64, filtered by the camera's filter (filters.py)
    aovs: dict[str, np.ndarray]          # node name -> (h, w, 3)
    camera_rays: int
    requests: int
    seconds: float


@dataclass
class RenderResult:
    image: np.ndarray                    # (H, W, 3) float64
    aovs: dict[str, np.ndarray]
    seconds: float
    samples: int
    rays: int
    requests: int
    phases: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)   # the network's ops' warnings (said once each)


class Renderer:
    """Renders tiles of ``scene`` with ``network`` (anything with ``output``, ``nodes``, ``forget``)."""

    def __init__(self, scene, network, settings: RenderSettings):
        self.scene = scene
        self.network = network
        self.settings = settings
        self.key = stream_key(settings.seed, "renderer")
        self.filter = PixelFilter.from_desc(getattr(scene.camera, "filter", None))

    def tiles(self) -> list[Tile]:
        cam = self.scene.camera
        return make_tiles(cam.width, cam.height, self.settings.tile_size)

    def render_tile(self, tile: Tile) -> TileResult:
        """Render one tile; its samples go in passes of at most MAX_PASS_SAMPLES camera samples, so
        memory stays bounded at any spp. Samples are keyed by (pixel, sample index), so the passes
        change nothing but the order of the final sum."""
        t0 = time.perf_counter()
        spp = self.settings.spp
        per_pass = max(1, MAX_PASS_SAMPLES // (tile.width * tile.height))
        rgb = np.zeros((tile.height, tile.width, 3))
        aovs: dict[str, np.ndarray] = {}
        rays = requests = 0
        for s0 in range(0, spp, per_pass):
            p_rgb, p_aovs, p_rays, p_req = self._render_pass(tile, s0, min(spp, s0 + per_pass))
            rgb += p_rgb
            for k, v in p_aovs.items():
                aovs[k] = aovs[k] + v if k in aovs else v
            rays += p_rays
            requests += p_req
        rgb /= spp
        aovs = {k: v / spp for k, v in aovs.items()}
        return TileResult(tile, rgb, aovs, rays, requests, time.perf_counter() - t0)

    def _render_pass(self, tile: Tile, s0: int, s1: int):
        """Samples s0 <= s < s1 of every pixel of the tile: per-pixel sums of radiance and AOVs."""
        scene, settings = self.scene, self.settings
        cam = scene.camera
        n_samples = s1 - s0
        m = tile.width * tile.height * n_samples
        origin, direction = np.empty((m, 3)), np.empty((m, 3))
        sample_id = np.empty(m, dtype=np.uint64)
        gx = math.ceil(math.sqrt(settings.spp))
        gy = math.ceil(settings.spp / gx)
        camera_rays(self.key, tile.x0, tile.y0, tile.width, tile.height, cam.width, cam.height, settings.spp, s0, s1,
                    gx, gy, gx * gy != settings.spp, cam.tan_x, cam.tan_y,
                    np.ascontiguousarray(cam.to_world[:3, :3]), cam.origin, origin, direction, sample_id,
                    self.filter.kind, self.filter.radius, self.filter.values, self.filter.cumulative)
        clip = cam.clip_range(direction) if hasattr(cam, "clip_range") else None
        first_tmax = None
        if clip is not None:  # the camera's near/far clip: rays start at near, reach to far
            origin += direction * clip[0][:, None]
            first_tmax = clip[1] - clip[0]
        radiance = np.zeros((m, 3))
        hits = follow_specular(scene, self.key, origin, direction, sample_id, DIM_FRESNEL, emitted=radiance,
                               first_tmax=first_tmax)
        aovs: dict[str, np.ndarray] = {}
        if len(hits):
            bundle = hits.bundle()
            radiance[hits.ray] += hits.weight * self.network.output.compute(bundle)
            if settings.aovs:
                for name, op in self.network.nodes.items():
                    layer = np.zeros((m, 3))
                    layer[hits.ray] = hits.weight * op.compute(bundle)
                    aovs[name] = layer
                self.network.forget()
        shape = (tile.height, tile.width, n_samples, 3)
        return (radiance.reshape(shape).sum(axis=2), {k: v.reshape(shape).sum(axis=2) for k, v in aovs.items()},
                hits.segments, len(hits))

    def render(self, progress: Callable[[TileResult, int, int], None] | None = None,
               tiles: list[Tile] | None = None) -> RenderResult:
        """Render all tiles on ``settings.threads`` threads and assemble the image."""
        cam = self.scene.camera
        tiles = self.tiles() if tiles is None else tiles
        image = np.zeros((cam.height, cam.width, 3))
        aovs: dict[str, np.ndarray] = {}
        t0 = time.perf_counter()
        rays0 = self.scene.tracer.rays_traced
        requests = 0
        done = 0
        with ThreadPoolExecutor(max(1, self.settings.threads), thread_name_prefix="tile") as pool:
            for res in pool.map(self.render_tile, tiles):
                self.place(image, aovs, res)
                requests += res.requests
                done += 1
                if progress:
                    progress(res, done, len(tiles))
        secs = time.perf_counter() - t0
        return RenderResult(image, aovs, secs, cam.width * cam.height * self.settings.spp,
                            self.scene.tracer.rays_traced - rays0, requests,
                            warnings=network_warnings(self.network))

    @staticmethod
    def place(image: np.ndarray, aovs: dict[str, np.ndarray], res: TileResult) -> None:
        t = res.tile
        image[t.y0:t.y1, t.x0:t.x1] = res.rgb
        for k, v in res.aovs.items():
            aovs.setdefault(k, np.zeros_like(image))[t.y0:t.y1, t.x0:t.x1] = v
