"""A throwaway cluster on this machine: a redis-server on a free port and N worker processes.

For benchmarks and experiments (``with LocalCluster(workers=2) as c: render_on_cluster(c.url, ...)``);
everything it starts is killed on exit.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import redis

from ..distribution.link import ClusterError


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalCluster:
    """redis-server + ``workers`` ``lightnet serve lightop`` processes (``url`` names an existing Redis
    instead of starting one)."""

    def __init__(self, workers: int = 1, url: str | None = None, network: str | None = None,
                 extra_args: list[str] | None = None, unix_socket: bool = False):
        self.n = workers
        self.network = network
        self.extra = extra_args or []
        self.own_redis = url is None
        self.port = free_port() if url is None else None
        self.procs: list[subprocess.Popen] = []
        self.dir = tempfile.mkdtemp(prefix="lightnet-cluster-")
        # unix_socket: everything on this machine talks to Redis over a Unix socket (no TCP stack)
        self.socket = os.path.join(self.dir, "redis.sock") if unix_socket and url is None else None
        self.url = url or (f"unix://{self.socket}?db=0" if self.socket else f"redis://127.0.0.1:{self.port}/0")

    def __enter__(self) -> "LocalCluster":
        try:
            if self.own_redis:
                exe = shutil.which("redis-server") or "/usr/bin/redis-server"
                self.procs.append(subprocess.Popen(
                    [exe, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no",
                     "--dir", self.dir, *(["--unixsocket", self.socket, "--unixsocketperm", "700"] if self.socket else [])],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
                self._wait(lambda: redis.Redis.from_url(self.url, socket_timeout=1).ping(), "redis-server")
            for i in range(self.n):
                self.add_worker()
            r = redis.Redis.from_url(self.url)
            self._wait(lambda: len(list(r.scan_iter(match="ln:worker:lightop:*"))) >= self.n, "workers")
        except BaseException:
            self.__exit__()
            raise
        return self

    def add_worker(self, kind: str = "lightop", *args: str) -> subprocess.Popen:
        log = open(os.path.join(self.dir, f"{kind}{len(self.procs)}.log"), "wb")
        cmd = [sys.executable, "-m", "lightnet.cli", "serve", kind, "--redis", self.url, *self.extra, *args]
        if self.network:
            cmd += ["--network", self.network]
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def _wait(self, ok, what: str, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if ok():
                    return
            except redis.ConnectionError:
                pass
            time.sleep(0.05)
        raise ClusterError(f"local cluster: {what} did not start within {timeout:.0f}s (logs in {self.dir})")

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        self.procs.clear()
