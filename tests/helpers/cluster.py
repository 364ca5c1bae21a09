"""Test utilities: embedded and cluster renders side by side, workers that know the test ops (the
redis-server and worker harness itself is the library's, lightnet.cluster.local)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import redis

from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.options import ClusterOptions
from lightnet.network import build_network, parse_manifest
from lightnet.render import RenderResult, Renderer, RenderSettings
from lightnet.scene import load_scene
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import Workers

HERE = Path(__file__).resolve().parent
TESTS = HERE.parent     # on a worker's PYTHONPATH, so ``--import helpers.plugin_ops`` finds the test ops
REPO = TESTS.parent
FAST = dict(idle_ms=1000, slot_ttl_ms=1500, ready_timeout=90, reply_timeout=90)


def manifest(name: str, nodes: dict, output: str):
    return parse_manifest({"network": name, "output": output, "nodes": nodes}, source=name)


def settings(spp: int = 2, threads: int = 2, tile: int = 16, aovs: bool = False) -> RenderSettings:
    return RenderSettings(spp=spp, seed=3, tile_size=tile, threads=threads, aovs=aovs)


def pathtrace_net(name: str, replicas: int = 2):
    """A network of one cluster-placed pathtrace node (3 diffuse bounces) with ``replicas`` replicas."""
    return manifest(name, {"pt": {"op": "pathtrace", "params": {"max_diffuse_bounces": 3},
                                  "placement": "cluster", "replicas": replicas}}, "pt")


def embedded_result(scene_path: Path, m, st: RenderSettings) -> RenderResult:
    """``m`` rendered in this process: the reference every cluster and API render is compared to."""
    scene = load_scene(scene_path)
    net = build_network(m, scene, memo=st.aovs, seed=st.seed)
    net.setup()
    res = Renderer(scene, net, st).render()
    net.close()
    return res


def embedded(scene_path: Path, m, st: RenderSettings) -> np.ndarray:
    return embedded_result(scene_path, m, st).image


def cluster(url: str, scene_path: Path, m, st: RenderSettings, progress=None, local_renderer=True, **opts):
    coord = FrameDispatcher(url, ClusterOptions(**{**FAST, **opts}), local_renderer=local_renderer)
    res = coord.render(scene_path, m, st, progress)
    return res, coord


def plugin_workers(url: str, logdir: Path) -> Workers:
    """The library's worker harness, with the test ops (plugin_ops.py beside this file) imported and
    every helper module importable (``--import helpers.leftover_ops``), INFO logs and a scene cache of
    the test's own."""
    return Workers(url, logdir, args=["--import", "helpers.plugin_ops", "--log-level", "INFO"],
                   env={"PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
                        "LIGHTNET_CACHE": str(logdir / "cache")})


def serving(workers_factory, redis_server, network: str, kinds: tuple[str, ...] = ("lightop",)):
    """A Workers group (from the ``workers_factory`` fixture) and one process per entry of ``kinds``
    (``lightnet serve KIND --network NETWORK``), returned once each has announced itself."""
    w = workers_factory(redis_server.url)
    procs = [w.start(kind, "--network", network) for kind in kinds]
    for kind, p in zip(kinds, procs):
        w.wait_alive(redis_server.client(), kind, [p.name])
    return w, procs


def left_behind(r: redis.Redis, session: str) -> list[str]:
    """The keys of ``session`` still in Redis, but its dead-letter stream (kept for inspection)."""
    k = SessionKeys(session)
    return sorted(key for key in (b.decode() for b in r.scan_iter(match=k.pattern)) if key != k.dead)



def max_rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-6)).max())
