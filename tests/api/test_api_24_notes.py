"""Issue 24, item 5: the Helm chart's notes link only pages the coordinator serves (no CDN /docs)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from helpers.coordinator import Coordinator

NOTES = Path(__file__).resolve().parents[2] / "helm" / "lightnet" / "templates" / "NOTES.txt"


@pytest.fixture(scope="module")
def coord(redis_server, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("coord24n")) as c:
        yield c


def test_every_localhost_page_in_the_helm_notes_is_served(coord):
    paths = re.findall(r"http://localhost:8000(/[\w./-]*)", NOTES.read_text())
    assert "/openapi.json" in paths and "/docs" not in paths
    with coord.client() as http:
        for path in paths:
            assert http.get(path).status_code == 200, path
