"""Issue 24, item 5: /openapi.json declares the bearer token (securitySchemes, HTTP bearer) and marks
exactly the operations the token gate (auth_middleware.TokenGate) guards: every /v1 route, none of
/healthz, /readyz, /metrics. Checked against the running gate: each marked operation answers 401
without the token, each unmarked one does not. A coordinator without a token declares none. No
page of the app loads anything from another host (the app serves no Swagger UI or ReDoc, whose
scripts come from a CDN: docs/http-api.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from helpers.coordinator import Coordinator

TOKEN = "openapi-test-token-0123456789"
STATIC = Path(__file__).resolve().parents[2] / "services" / "coordinator" / "lightnet_coordinator" / "static"
METHODS = ("get", "post", "put", "patch", "delete")


@pytest.fixture(scope="module")
def secured(redis_server, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("openapi-token"),
                     env={"LIGHTNET_API_TOKEN": TOKEN}) as c:
        yield c


@pytest.fixture(scope="module")
def open_coord(redis_server, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("openapi-open")) as c:
        yield c


def operations(schema: dict):
    for path, item in schema["paths"].items():
        for method in METHODS:
            if method in item:
                yield path, method, item[method]


def test_the_schema_declares_the_bearer_token(secured):
    with secured.client() as anon:
        schema = anon.get("/openapi.json").json()
    assert schema["components"]["securitySchemes"] == {"HTTPBearer": {"type": "http", "scheme": "bearer"}}


def test_exactly_the_gated_operations_are_marked_and_the_gate_agrees(secured):
    with secured.client() as anon, secured.client(TOKEN) as authed:
        schema = anon.get("/openapi.json").json()
        ops = list(operations(schema))
        v1 = [(p, m, op) for p, m, op in ops if p.startswith("/v1/") or p == "/v1"]
        root = [(p, m, op) for p, m, op in ops if (p, m, op) not in v1]
        assert len(v1) >= 15 and {p for p, _, _ in root} >= {"/healthz", "/readyz", "/metrics"}
        for path, method, op in v1:
            assert op.get("security") == [{"HTTPBearer": []}], (method, path)
            url = re.sub(r"\{[^}]+\}", "j-none", path)
            r = anon.request(method.upper(), url)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", (method, path, r.status_code)
        for path, method, op in root:
            assert "security" not in op, (method, path)
            assert anon.request(method.upper(), path).status_code != 401, (method, path)
        # the token opens what the schema marks (a listing, not a 401)
        assert authed.get("/v1/jobs").status_code == 200


def test_a_coordinator_without_a_token_declares_none(open_coord):
    with open_coord.client() as anon:
        schema = anon.get("/openapi.json").json()
        assert "securitySchemes" not in schema.get("components", {})
        assert not [(p, m) for p, m, op in operations(schema) if "security" in op]
        assert anon.get("/v1/jobs").status_code == 200


def test_no_cdn_docs_page_and_no_page_loads_another_host(open_coord):
    with open_coord.client() as anon:
        for path in ("/docs", "/redoc", "/docs/oauth2-redirect"):
            assert anon.get(path).status_code == 404, path
        pages = {"/": anon.get("/").text}
    for f in STATIC.iterdir():
        pages[f.name] = f.read_text()
    for name, text in pages.items():
        # every script, style sheet and image the viewer loads is its own (/static/...) or inline
        for ref in re.findall(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", text):
            assert not re.match(r"(https?:)?//", ref), (name, ref)
        assert not re.search(r"""(?:import|fetch)\(\s*["'](https?:)?//""", text), name
