"""Fixtures of the API tests: a real redis-server on a free port and real worker processes."""

from __future__ import annotations

from pathlib import Path

import pytest

from .apihelpers import REDIS_SERVER, RedisServer, Workers


@pytest.fixture(scope="module")
def redis_srv(tmp_path_factory):
    if not Path(REDIS_SERVER).exists():
        pytest.fail("redis-server not installed (scripts/test.sh installs it)")
    srv = RedisServer(tmp_path_factory.mktemp("redis")).start()
    yield srv
    srv.kill()


@pytest.fixture(scope="module")
def lightop(redis_srv, tmp_path_factory):
    """One ``lightnet serve lightop`` worker for the module's cluster-placed jobs."""
    w = Workers(redis_srv.url, tmp_path_factory.mktemp("workers"))
    name = w.start("lightop").name
    w.wait_alive(redis_srv.client(), "lightop", [name])
    yield w
    w.stop_all()
