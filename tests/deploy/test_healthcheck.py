"""The containers' health check (deploy/healthcheck.py) against a real password-protected Redis:
it finds the worker's own announcement with the password from the environment (the way
docs/security.md recommends), and a wrong password is unhealthy even for the liveness probe,
which otherwise rides out an unreachable Redis."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

from lightnet.distribution.keys import worker_alive
from lightnet.cluster.local import RedisServer

REPO = Path(__file__).resolve().parents[2]
PW = "hc-Pa55word"


def _check(url: str, *args: str, password: str | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LIGHTNET_REDIS")}
    env["LIGHTNET_REDIS"] = url
    if password is not None:
        env["LIGHTNET_REDIS_PASSWORD"] = password
    return subprocess.run([sys.executable, str(REPO / "deploy" / "healthcheck.py"), "lightop", *args],
                          capture_output=True, text=True, timeout=timeout, env=env)


def test_health_check_with_a_password_from_the_environment(tmp_path):
    with RedisServer(tmp_path, password=PW) as srv:
        none_yet = _check(srv.url, password=PW)
        assert none_yet.returncode == 1 and "no live lightop worker" in none_yet.stdout
        srv.client().set(worker_alive("lightop", f"lightop-{socket.gethostname()}-1-abcd"), "1", px=60000)
        ok = _check(srv.url, password=PW)
        assert ok.returncode == 0 and ok.stdout.startswith("ok:"), ok.stdout + ok.stderr
        wrong = _check(srv.url, "--redis-down-ok", password="not-it")
        assert wrong.returncode == 1 and "refused" in wrong.stdout, wrong.stdout + wrong.stderr
        assert "not-it" not in wrong.stdout + wrong.stderr
    down = _check(srv.url, "--redis-down-ok", password=PW)  # Redis gone: ride it out
    assert down.returncode == 0 and "unreachable" in down.stdout


def test_liveness_rides_out_a_redis_that_accepts_but_never_answers():
    """A hung Redis (connections accepted, nothing answered) is an unreachable one: the liveness
    probe passes instead of outliving its own timeout (which counts as a failure) in retries."""
    listener = socket.create_server(("127.0.0.1", 0))
    accepted: list[socket.socket] = []
    stop = threading.Event()

    listener.settimeout(0.2)  # so the thread sees stop (a close() does not wake accept() on Linux)

    def accept_and_stay_silent() -> None:
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            accepted.append(conn)

    t = threading.Thread(target=accept_and_stay_silent, daemon=True)
    t.start()
    try:
        port = listener.getsockname()[1]
        # the timeout only catches a hang; the probe's own limit is 5 s (helm, compose)
        hung = _check(f"redis://127.0.0.1:{port}/0", "--redis-down-ok", password=PW, timeout=20)
        assert hung.returncode == 0 and "unreachable" in hung.stdout, hung.stdout + hung.stderr
        assert accepted, "the health check never connected"
    finally:
        stop.set()
        t.join(10)
        listener.close()
        for conn in accepted:
            conn.close()
