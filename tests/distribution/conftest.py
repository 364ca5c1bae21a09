"""Fixtures for the distribution tests: real worker processes on the module's redis-server
(``redis_server``, tests/conftest.py).

Everything started here is killed in teardown, and every wait has a timeout, so a broken build
fails these tests instead of hanging them.
"""

from __future__ import annotations

import pytest

from lightnet.cluster.local import Workers

from helpers.cluster import plugin_workers
from helpers.redis_cluster import redis_cluster  # noqa: F401  (one Redis Cluster for the session's tests)


@pytest.fixture
def workers_factory(tmp_path):
    made: list[Workers] = []

    def make(url: str) -> Workers:
        made.append(plugin_workers(url, tmp_path))
        return made[-1]
    yield make
    for w in made:
        w.stop_all()


@pytest.fixture(scope="module")
def pool(redis_server, tmp_path_factory):
    """Two generic LightOp workers shared by a module's tests (workers serve any session)."""
    w = plugin_workers(redis_server.url, tmp_path_factory.mktemp("pool"))
    names = [w.start("lightop").name for _ in range(2)]
    w.wait_alive(redis_server.client(), "lightop", names)
    yield w
    w.stop_all()
