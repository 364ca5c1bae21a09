"""Fixtures of the API tests: a real redis-server on a free port and real worker processes."""

from __future__ import annotations

import pytest

from lightnet.cluster.local import RedisServer

from .apihelpers import plugin_workers


@pytest.fixture(scope="module")
def redis_srv(tmp_path_factory):
    with RedisServer(tmp_path_factory.mktemp("redis")) as srv:
        yield srv


@pytest.fixture(scope="module")
def lightop(redis_srv, tmp_path_factory):
    """One ``lightnet serve lightop`` worker for the module's cluster-placed jobs."""
    w = plugin_workers(redis_srv.url, tmp_path_factory.mktemp("workers"))
    name = w.start("lightop").name
    w.wait_alive(redis_srv.client(), "lightop", [name])
    yield w
    w.stop_all()


@pytest.fixture(scope="module")
def http(coord):
    """A client of the module's own ``coord`` fixture (its Coordinator, with the limits it tests)."""
    with coord.client() as c:
        yield c
