"""The containers' health check (deploy/healthcheck.py) against a real password-protected Redis:
it finds the worker's own announcement with the password from the environment (the way
docs/security.md recommends), and a wrong password is unhealthy even for the liveness probe,
which otherwise rides out an unreachable Redis."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import redis

REPO = Path(__file__).resolve().parents[2]
REDIS_SERVER = "/usr/bin/redis-server"
PW = "hc-Pa55word"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check(url: str, *args: str, password: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LIGHTNET_REDIS")}
    env["LIGHTNET_REDIS"] = url
    if password is not None:
        env["LIGHTNET_REDIS_PASSWORD"] = password
    return subprocess.run([sys.executable, str(REPO / "deploy" / "healthcheck.py"), "lightop", *args],
                          capture_output=True, text=True, timeout=60, env=env)


def test_health_check_with_a_password_from_the_environment(tmp_path):
    assert Path(REDIS_SERVER).exists(), "redis-server not installed (scripts/test.sh installs it)"
    port = _free_port()
    proc = subprocess.Popen([REDIS_SERVER, "--port", str(port), "--bind", "127.0.0.1", "--save", "",
                             "--appendonly", "no", "--dir", str(tmp_path), "--requirepass", PW],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        r = redis.Redis(port=port, password=PW)
        deadline = time.monotonic() + 10
        while True:
            try:
                r.ping()
                break
            except redis.ConnectionError:
                assert time.monotonic() < deadline, "redis-server did not start"
                time.sleep(0.05)
        url = f"redis://127.0.0.1:{port}/0"
        none_yet = _check(url, password=PW)
        assert none_yet.returncode == 1 and "no live lightop worker" in none_yet.stdout
        r.set(f"ln:worker:lightop:lightop-{socket.gethostname()}-1-abcd", "1", px=60000)
        ok = _check(url, password=PW)
        assert ok.returncode == 0 and ok.stdout.startswith("ok:"), ok.stdout + ok.stderr
        wrong = _check(url, "--redis-down-ok", password="not-it")
        assert wrong.returncode == 1 and "refused" in wrong.stdout, wrong.stdout + wrong.stderr
        assert "not-it" not in wrong.stdout + wrong.stderr
    finally:
        proc.kill()
        proc.wait()
    down = _check(f"redis://127.0.0.1:{port}/0", "--redis-down-ok", password=PW)  # Redis gone: ride it out
    assert down.returncode == 0 and "unreachable" in down.stdout
