"""Fixtures for the distribution tests: a real redis-server on a free port, real worker processes.

Everything started here is killed in teardown, and every wait has a timeout, so a broken build
fails these tests instead of hanging them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from .helpers import REDIS_SERVER, RedisServer, Workers


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory):
    # Not optional: scripts/test.sh installs it, so its absence is a broken setup, not a skip.
    assert Path(REDIS_SERVER).exists(), "redis-server not installed (scripts/test.sh installs it)"
    srv = RedisServer(tmp_path_factory.mktemp("redis")).start()
    yield srv
    srv.kill()


@pytest.fixture
def workers_factory(tmp_path):
    made: list[Workers] = []

    def make(url: str) -> Workers:
        w = Workers(url, tmp_path)
        made.append(w)
        return w
    yield make
    for w in made:
        w.stop_all()


@pytest.fixture(scope="module")
def pool(redis_server, tmp_path_factory):
    """Two generic LightOp workers shared by a module's tests (workers serve any session)."""
    w = Workers(redis_server.url, tmp_path_factory.mktemp("pool"))
    names = [w.start("lightop").name for _ in range(2)]
    w.wait_alive(redis_server.client(), "lightop", names)
    yield w
    w.stop_all()


