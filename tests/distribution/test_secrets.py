"""Secrets: a Redis password never shows in logs, errors or `ps`; it may come from the URL, the
environment or a file; TLS (rediss://) against a redis-server with a self-signed certificate."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import redis

from lightnet.distribution.link import connect, redact, without_password
from lightnet.errors import ClusterError
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import RedisServer

from helpers.cluster import cluster, embedded, manifest, max_rel_diff, settings
from helpers.scene_docs import scene_file

PW = "s3cret-Pa55word-do-not-print"


def test_redact_and_strip():
    cases = {
        f"redis://:{PW}@h:1/0": ("redis://:***@h:1/0", "redis://h:1/0"),
        f"redis://lightop:{PW}@h:1/0": ("redis://lightop:***@h:1/0", "redis://lightop@h:1/0"),
        f"rediss://u:{PW}@h/0?ssl_ca_certs=/ca.pem": ("rediss://u:***@h/0?ssl_ca_certs=/ca.pem",
                                                       "rediss://u@h/0?ssl_ca_certs=/ca.pem"),
        f"redis://h/0?password={PW}&db=1": ("redis://h/0?password=***&db=1", "redis://h/0?db=1"),
        f"unix:///run/redis.sock?password={PW}": ("unix:///run/redis.sock?password=***", "unix:///run/redis.sock"),
        "redis://h:1/0": ("redis://h:1/0", "redis://h:1/0"),
    }
    for url, (red, stripped) in cases.items():
        assert redact(url) == red
        assert without_password(url) == (stripped, None if stripped == url else PW)
    assert without_password("redis://:p%40ss@h/0") == ("redis://h/0", "p@ss")   # URL-encoded


@pytest.fixture
def secured(tmp_path):
    with RedisServer(tmp_path, password=PW) as srv:
        yield srv.port


def _cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()


def test_password_in_the_url_never_shows(secured, workers_factory, tmp_path, monkeypatch):
    monkeypatch.delenv("LIGHTNET_REDIS_PASSWORD", raising=False)
    url = f"redis://:{PW}@127.0.0.1:{secured}/0"
    w = workers_factory(url)
    p = w.start("lightop", "--network", "pw-url")
    w.wait_alive(redis.Redis(port=secured, password=PW), "lightop", [p.name])
    # `ps`: the worker re-executed itself with the password moved to its environment
    cmd = _cmdline(p.pid)
    assert PW not in cmd and f"127.0.0.1:{secured}" in cmd, cmd
    m = manifest("pw-url", {"d": {"op": "direct", "placement": "cluster"}}, "d")
    sp, st = scene_file(tmp_path, 16), settings()
    res, _ = cluster(url, sp, m, st)
    assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5
    log = p.log.read_text()
    assert "serving" in log and PW not in log
    # Errors name the server, never the password
    bad = f"redis://:wrong-{PW}@127.0.0.1:{secured}/0"
    with pytest.raises(ClusterError) as e:
        FrameDispatcher(bad, local_renderer=True, notice=None).open(sp, m, st)
    assert "***" in str(e.value) and PW not in str(e.value)
    with pytest.raises(ClusterError) as e:
        connect(f"http://:{PW}@h/0")
    assert PW not in str(e.value)


def test_password_from_the_environment_or_a_file(secured, workers_factory, tmp_path, monkeypatch):
    url = f"redis://127.0.0.1:{secured}/0"
    m = manifest("pw-env", {"d": {"op": "direct", "placement": "cluster"}}, "d")
    sp, st = scene_file(tmp_path, 16), settings()
    ref = embedded(sp, m, st)
    pwfile = tmp_path / "redis-password"
    pwfile.write_text(PW + "\n")
    pwfile.chmod(0o600)
    w = workers_factory(url)
    monkeypatch.delenv("LIGHTNET_REDIS_PASSWORD", raising=False)
    p1 = w.start("lightop", "--network", "pw-env", "--redis-password-file", str(pwfile))
    monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", PW)
    p2 = w.start("lightop", "--network", "pw-env")
    w.wait_alive(redis.Redis(port=secured, password=PW), "lightop", [p1.name, p2.name])
    res, _ = cluster(url, sp, m, st)    # this process: the password from the environment
    assert max_rel_diff(res.image, ref) <= 1e-5
    monkeypatch.delenv("LIGHTNET_REDIS_PASSWORD")
    monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD_FILE", str(pwfile))
    res, _ = cluster(url, sp, m, st)    # and from the file
    assert max_rel_diff(res.image, ref) <= 1e-5
    monkeypatch.delenv("LIGHTNET_REDIS_PASSWORD_FILE")
    with pytest.raises(ClusterError, match="cannot reach Redis"):    # no password at all: a clear error
        cluster(url, sp, m, st)
    for p in (p1, p2):
        assert PW not in _cmdline(p.pid) and PW not in p.log.read_text()


def _certificates(d: Path) -> tuple[Path, Path, Path]:
    """A CA and a server certificate for 127.0.0.1 it signed, made here with openssl."""
    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)
    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.crt", "-days", "1",
        "-subj", "/CN=lightnet-test-ca")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out", "server.csr",
        "-subj", "/CN=127.0.0.1")
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    run("x509", "-req", "-in", "server.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial",
        "-out", "server.crt", "-days", "1", "-extfile", "ext.cnf")
    return d / "ca.crt", d / "server.crt", d / "server.key"


@pytest.fixture
def tls_redis(tmp_path):
    if shutil.which("openssl") is None:
        pytest.fail("needs openssl (scripts/test.sh installs it)")
    with RedisServer(tmp_path, password=PW, tls=_certificates(tmp_path)) as srv:
        yield srv


def test_tls_rediss_with_a_self_signed_certificate(tls_redis, workers_factory, tmp_path, monkeypatch):
    port, url = tls_redis.port, tls_redis.url
    monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", PW)
    # The same port without TLS, and TLS without trusting the CA, are refused.
    with pytest.raises((redis.ConnectionError, redis.TimeoutError)):
        redis.Redis(port=port, password=PW, socket_timeout=2, socket_connect_timeout=2).ping()
    with pytest.raises(redis.ConnectionError):
        connect(f"rediss://127.0.0.1:{port}/0").ping()
    w = workers_factory(url)
    p = w.start("lightop", "--network", "tls")
    w.wait_alive(connect(url), "lightop", [p.name])
    m = manifest("tls", {"d": {"op": "direct", "placement": "cluster"}}, "d")
    sp, st = scene_file(tmp_path, 16), settings()
    res, _ = cluster(url, sp, m, st)
    assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5


DOCS = Path(__file__).resolve().parents[2] / "docs" / "security.md"


@pytest.fixture
def own_redis(tmp_path):
    with RedisServer(tmp_path) as srv:
        yield srv


def test_the_acl_users_of_docs_security_render_a_frame(own_redis, workers_factory, tmp_path, monkeypatch):
    rules = [line.split() for line in DOCS.read_text().splitlines() if line.startswith("ACL SETUSER ")]
    roles = [r[2] for r in rules if r[2] != "default"]
    assert roles == ["lightop", "mux", "renderer", "coordinator"]
    admin = own_redis.client()
    for rule in rules:   # the default user goes off last
        admin.execute_command(*[w.replace("CHANGE-ME-", "test-pw-") for w in rule])
    with pytest.raises(redis.AuthenticationError):
        own_redis.client().ping()
    url = {role: f"redis://{role}@127.0.0.1:{own_redis.port}/0" for role in roles}

    def start(role, kind, *args):
        monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", f"test-pw-{role}")
        return workers_factory(url[role]).start(kind, *args)
    procs = [start("lightop", "lightop") for _ in range(2)] + [start("renderer", "renderer"), start("mux", "mux")]
    monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", "test-pw-coordinator")
    watch = connect(url["coordinator"])
    waiter = workers_factory(url["coordinator"])
    waiter.wait_alive(watch, "lightop", [p.name for p in procs[:2]])
    waiter.wait_alive(watch, "renderer", [procs[2].name])
    waiter.wait_alive(watch, "mux", [procs[3].name])
    m = manifest("acl", {"pm": {"op": "photonmap", "placement": "cluster", "replicas": 2,
                                "params": {"map": "global", "photons": 20000, "chunk_size": 4000, "k": 20}}},
                 "pm")
    sp, st = scene_file(tmp_path, 16), settings()
    res, coord = cluster(url["coordinator"], sp, m, st, local_renderer=False, mux="service")
    assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5
    assert coord.last_report["renderers"]            # the renderer service rendered it
    assert "pm:mux" in coord.last_report["lighting"]  # through the mux service
    assert sum(v.get("ran", 0) for v in coord.last_report["lighting"].values()) == 5   # chunks fanned out
    for p in procs:
        assert p.poll() is None
        log = p.log.read_text()
        assert "NOPERM" not in log and "no permissions" not in log, log[-3000:]
