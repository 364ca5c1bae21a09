"""Fixtures of the API tests: real worker processes on the module's redis-server (``redis_server``,
tests/conftest.py)."""

from __future__ import annotations

import pytest

from helpers.cluster import plugin_workers


@pytest.fixture(scope="module")
def lightop(redis_server, tmp_path_factory):
    """One ``lightnet serve lightop`` worker for the module's cluster-placed jobs."""
    w = plugin_workers(redis_server.url, tmp_path_factory.mktemp("workers"))
    name = w.start("lightop").name
    w.wait_alive(redis_server.client(), "lightop", [name])
    yield w
    w.stop_all()


@pytest.fixture(scope="module")
def http(coord):
    """A client of the module's own ``coord`` fixture (its Coordinator, with the limits it tests)."""
    with coord.client() as c:
        yield c
