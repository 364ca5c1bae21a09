"""Test utilities: a throwaway redis-server, worker processes, embedded and cluster renders side by side."""

from __future__ import annotations

import copy
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import redis
import yaml

from lightnet.distribution.options import ClusterOptions
from lightnet.network import build_network, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene
from lightnet.services.coordinator import Coordinator

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"
REDIS_SERVER = shutil.which("redis-server") or "/usr/bin/redis-server"
FAST = dict(idle_ms=1000, slot_ttl_ms=1500, ready_timeout=90, reply_timeout=90)


def manifest(name: str, nodes: dict, output: str):
    return parse_manifest({"network": name, "output": output, "nodes": nodes}, source=name)


def settings(spp: int = 2, threads: int = 2, tile: int = 16, aovs: bool = False) -> RenderSettings:
    return RenderSettings(spp=spp, seed=3, tile_size=tile, threads=threads, aovs=aovs)


def embedded(scene_path: Path, m, st: RenderSettings) -> np.ndarray:
    scene = load_scene(scene_path)
    net = build_network(m, scene, memo=st.aovs, seed=st.seed)
    net.setup()
    img = Renderer(scene, net, st).render().image
    net.close()
    return img


def cluster(url: str, scene_path: Path, m, st: RenderSettings, progress=None, local_renderer=True, **opts):
    coord = Coordinator(url, ClusterOptions(**{**FAST, **opts}), local_renderer=local_renderer)
    res = coord.render(load_scene(scene_path), m, st, scene_path, progress)
    return res, coord


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RedisServer:
    """A throwaway redis-server (no persistence) that tests may kill and restart on the same port."""

    def __init__(self, workdir: Path):
        self.port = free_port()
        self.workdir = workdir
        self.proc: subprocess.Popen | None = None
        self.url = f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> "RedisServer":
        self.proc = subprocess.Popen(
            [REDIS_SERVER, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no",
             "--dir", str(self.workdir), "--protected-mode", "no"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                redis.Redis(port=self.port, socket_timeout=1).ping()
                return self
            except redis.ConnectionError:
                time.sleep(0.02)
        raise RuntimeError("redis-server did not start")

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def client(self) -> redis.Redis:
        return redis.Redis(port=self.port, socket_timeout=5)


class Workers:
    """Worker processes (``python -m lightnet.cli serve ...``) with logs; all killed at teardown."""

    def __init__(self, url: str, logdir: Path):
        self.url = url
        self.logdir = logdir
        self.procs: list[subprocess.Popen] = []

    def start(self, kind: str = "lightop", *args: str, name: str | None = None) -> subprocess.Popen:
        n = len(self.procs)
        name = name or f"{kind}{n}-{os.getpid()}"
        log = open(self.logdir / f"{name}.log", "wb")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
                   LIGHTNET_CACHE=str(self.logdir / "cache"))
        p = subprocess.Popen([sys.executable, "-m", "lightnet.cli", "serve", kind, "--redis", self.url,
                              "--name", name, "--import", "plugin_ops", "--log-level", "INFO", *args],
                             stdout=log, stderr=subprocess.STDOUT, env=env)
        p.name = name
        p.log = self.logdir / f"{name}.log"
        self.procs.append(p)
        return p

    def wait_alive(self, r: redis.Redis, kind: str, names: list[str], timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(r.exists(f"ln:worker:{kind}:{n}") for n in names):
                return
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"worker {p.name} exited: {p.log.read_text()[-2000:]}")
            time.sleep(0.05)
        raise TimeoutError(f"workers {names} did not come up")

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def scene_file(tmp_path: Path, size: int = 32, name: str = "scene.yaml") -> Path:
    doc = yaml.safe_load(CORNELL.read_text())
    doc = copy.deepcopy(doc)
    doc["camera"]["width"] = doc["camera"]["height"] = size
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def wait_until(condition, timeout: float, what: str, poll: float = 0.02):
    """Wait for ``condition()`` to be truthy and return its value; a generous ``timeout`` only turns a
    hang into a clear failure (no test outcome depends on how long the wait took)."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f}s waiting for {what}")
        time.sleep(poll)


def max_rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-6)).max())
