"""Fixtures for the distribution tests: a real redis-server on a free port, real worker processes.

Everything started here is killed in teardown, and every wait has a timeout, so a broken build
fails these tests instead of hanging them.
"""

from __future__ import annotations

import pytest

from lightnet.cluster.local import RedisServer, Workers

from .helpers import plugin_workers


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory):
    # Not optional: scripts/test.sh installs redis-server, so its absence fails here, not a skip.
    with RedisServer(tmp_path_factory.mktemp("redis")) as srv:
        yield srv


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
