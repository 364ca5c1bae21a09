"""A throwaway cluster on this machine: a redis-server on a free port and ``lightnet serve`` processes.

The one harness of the tests, benchmarks and experiments (``with LocalCluster(workers=2) as c:
render_on_cluster(c.url, ...)``). Every process it starts leads its own process group, so a stop
reaches whatever it spawned; every wait has a timeout, and a failure quotes the log to read.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import suppress
from pathlib import Path
from typing import Callable, Iterable, TypeVar

import redis

from ..distribution import keys
from ..errors import ClusterError

T = TypeVar("T")
# Worker names unique within this process, however many Workers groups share one Redis.
_SERIAL = itertools.count()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition: Callable[[], T], timeout: float, what: str, poll: float = 0.02,
               logs: Iterable[Path] = ()) -> T:
    """``condition()``'s first truthy value. The generous ``timeout`` only turns a hang into a clear
    error (quoting the end of each of ``logs``): no outcome depends on how long the wait took."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f}s waiting for {what}"
                               + "".join(f"\n--- {log}:\n{tail(log)}" for log in logs))
        time.sleep(poll)


def stop(procs: Iterable[subprocess.Popen], grace: float = 5.0) -> None:
    """SIGTERM to each process's group, SIGKILL to what is still running ``grace`` seconds later."""
    procs = list(procs)
    for p in procs:
        _signal_group(p, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            _signal_group(p, signal.SIGKILL)
            p.wait(timeout=10)


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    if p.poll() is None:
        with suppress(ProcessLookupError):
            os.killpg(p.pid, sig)


def tail(log: Path, n: int = 3000) -> str:
    """The end of a process's log, for an error message."""
    return log.read_text(errors="replace")[-n:] if log.exists() else "(no log)"


class RedisServer:
    """A redis-server without persistence on a free port, working in ``workdir`` (its log is
    ``redis-PORT.log`` there); it may be killed and started again on the same port. ``password``
    is required of clients (``--requirepass``); ``tls`` = (CA, certificate, key) serves TLS only."""

    def __init__(self, workdir: Path | str, password: str | None = None,
                 tls: tuple[Path, Path, Path] | None = None):
        self.workdir = Path(workdir)
        self.port = free_port()
        self.password = password
        self.log = self.workdir / f"redis-{self.port}.log"
        self.proc: subprocess.Popen | None = None
        self.args = ["--bind", "127.0.0.1", "--save", "", "--appendonly", "no", "--protected-mode", "no",
                     "--dir", str(self.workdir)]
        if password is not None:
            self.args += ["--requirepass", password]
        if tls is None:
            self.args += ["--port", str(self.port)]
            self.url = f"redis://127.0.0.1:{self.port}/0"
        else:
            ca, cert, key = tls
            self.args += ["--port", "0", "--tls-port", str(self.port), "--tls-cert-file", str(cert),
                          "--tls-key-file", str(key), "--tls-ca-cert-file", str(ca), "--tls-auth-clients", "no"]
            self.url = f"rediss://127.0.0.1:{self.port}/0?ssl_ca_certs={ca}"

    def start(self, timeout: float = 30) -> "RedisServer":
        exe = shutil.which("redis-server")
        if exe is None:
            raise ClusterError("redis-server is not on PATH (scripts/test.sh installs it)")
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen([exe, *self.args], stdout=log, stderr=subprocess.STDOUT,
                                         start_new_session=True)

        def up() -> bool:
            if self.proc.poll() is not None:
                raise ClusterError(f"redis-server exited ({self.proc.returncode}): {tail(self.log)}")
            try:
                return self.client(socket_timeout=1).ping()
            except (redis.ConnectionError, redis.TimeoutError):
                return False
        try:
            wait_until(up, timeout, f"redis-server on port {self.port}", logs=[self.log])
        except BaseException:
            self.kill()      # one that never answered would outlive its caller (its own session)
            raise
        return self

    def client(self, socket_timeout: float = 5) -> redis.Redis:
        return redis.Redis.from_url(self.url, password=self.password, socket_timeout=socket_timeout)

    def kill(self) -> None:
        """SIGKILL: gone at once, as in a crash."""
        if self.proc is not None:
            _signal_group(self.proc, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def __enter__(self) -> "RedisServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.kill()


class Workers:
    """``lightnet serve KIND`` processes against ``url``, each logging to ``logdir/NAME.log``;
    ``args`` and ``env`` go to every one (extra ops to import, a log level, a cache directory)."""

    def __init__(self, url: str, logdir: Path | str, args: Iterable[str] = (), env: dict[str, str] | None = None):
        self.url = url
        self.logdir = Path(logdir)
        self.args = list(args)
        self.env = env or {}
        self.procs: list[subprocess.Popen] = []

    def start(self, kind: str = "lightop", *args: str, name: str | None = None) -> subprocess.Popen:
        """One process (``name`` and ``log`` set on it); the environment is read now, so a caller
        may change it between starts."""
        name = name or f"{kind}{next(_SERIAL)}-{os.getpid()}"
        log = self.logdir / f"{name}.log"
        with open(log, "wb") as out:
            p = subprocess.Popen([sys.executable, "-m", "lightnet.cli", "serve", kind, "--redis", self.url,
                                  "--name", name, *self.args, *args],
                                 stdout=out, stderr=subprocess.STDOUT, env={**os.environ, **self.env},
                                 start_new_session=True)
        p.name, p.log = name, log
        self.procs.append(p)
        return p

    def wait_alive(self, r: redis.Redis, kind: str, names: list[str], timeout: float = 60) -> None:
        """Until each of ``names`` announces itself in ``r``; a worker that exits first fails at once."""
        def alive() -> bool:
            for p in self.procs:
                if p.poll() is not None and p.name in names:
                    raise ClusterError(f"{kind} {p.name} exited ({p.returncode}): {tail(p.log)}")
            return all(r.exists(keys.worker_alive(kind, n)) for n in names)
        wait_until(alive, timeout, f"{kind} workers {names}", poll=0.05,
                   logs=[self.logdir / f"{n}.log" for n in names])

    def stop_all(self) -> None:
        stop(self.procs)


class LocalCluster:
    """A RedisServer and ``workers`` ``lightnet serve lightop`` workers (``extra_args`` go to each) in
    a fresh temporary directory, which keeps the logs; everything is stopped on exit."""

    def __init__(self, workers: int = 1, extra_args: list[str] | None = None):
        self.n = workers
        self.dir = Path(tempfile.mkdtemp(prefix="lightnet-cluster-"))
        self.redis = RedisServer(self.dir)
        self.url = self.redis.url
        self.workers = Workers(self.url, self.dir, args=extra_args or ())

    def __enter__(self) -> "LocalCluster":
        try:
            self.redis.start()
            names = [self.workers.start().name for _ in range(self.n)]
            self.workers.wait_alive(self.redis.client(), "lightop", names)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.workers.stop_all()
        self.redis.kill()
