"""Issue 23, item 3: the token is checked before the body is read. An unauthenticated request is a
401 within milliseconds whatever its body: a body announced as 100 MB and never sent, malformed
JSON (was a 422: FastAPI parses the body before it runs the token dependency), a chunked body."""

from __future__ import annotations

import socket
import time

import pytest

from helpers.coordinator import Coordinator

TOKEN = "t0ken-for-issue-23-hardening"


@pytest.fixture(scope="module")
def gated(redis_server, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("gate"), env={"LIGHTNET_API_TOKEN": TOKEN},
                     concurrency=0) as coord:
        yield coord


def _raw(coord: Coordinator, head: bytes, body: bytes = b"", timeout: float = 10.0) -> tuple[bytes, float]:
    """Send ``head`` and part of a body on a raw socket; the first bytes of the answer and how long it took."""
    t0 = time.monotonic()
    with socket.create_connection(("127.0.0.1", coord.port), timeout=timeout) as s:
        s.sendall(head + body)
        try:
            got = s.recv(4096)
        except socket.timeout:
            got = b""
    return got, time.monotonic() - t0


def test_a_huge_unsent_body_without_token_is_refused_at_once(gated):
    head = (b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            b"Content-Length: 100000000\r\n\r\n")
    got, took = _raw(gated, head, b"{" + b" " * 1000)   # 99.99 MB never arrive
    assert got.startswith(b"HTTP/1.1 401"), got[:200]
    assert took < 2.0, took


def test_wrong_token_with_a_chunked_body_is_refused_at_once(gated):
    head = (b"POST /v1/scenes HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer nope\r\n"
            b"Content-Type: application/yaml\r\nTransfer-Encoding: chunked\r\n\r\n")
    got, took = _raw(gated, head, b"400\r\n" + b"a" * 1024 + b"\r\n")   # the rest never comes
    assert got.startswith(b"HTTP/1.1 401"), got[:200]
    assert took < 2.0, took


def test_malformed_json_without_token_is_401_not_422(gated):
    with gated.client() as anon:
        r = anon.post("/v1/jobs", content=b"{not json", headers={"Content-Type": "application/json"})
        assert r.status_code == 401, r.text
        assert r.json()["error"] == "unauthorized" and r.headers["www-authenticate"] == "Bearer"
        # lower-case scheme is the same scheme (RFC 7235); the token itself must match exactly
        ok = anon.get("/v1/jobs", headers={"Authorization": f"bearer {TOKEN}"})
        assert ok.status_code == 200, ok.text
        assert anon.get("/v1/jobs", headers={"Authorization": f"Bearer {TOKEN}x"}).status_code == 401
        assert anon.get("/healthz").status_code == 200
    with gated.client(TOKEN) as c:
        r = c.post("/v1/jobs", content=b"{not json", headers={"Content-Type": "application/json"})
        assert r.status_code == 422, r.text   # with the token the body is read and judged as before
