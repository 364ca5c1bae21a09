"""The HTTP API on a real Redis Cluster: jobs (the job store's Lua scripts, leases, stored tiles), the
SSE event stream (read by the coordinator's async cluster client), the cluster view, cancelling (the
session's keys deleted over every master): the single-Redis tests of tests/api/test_api.py collected
again with ``redis_server`` standing for the cluster (test_redis_cluster_paths.py says how)."""

from __future__ import annotations

import pytest

from helpers.cluster import plugin_workers
from helpers.redis_cluster import ClusterAsServer, assert_no_cross_slot   # fixture redis_cluster: conftest.py

from api.test_api import coord, cornell_id  # noqa: F401  (the API module's fixtures)
from api.test_api import (  # noqa: F401
    test_image_while_queued_is_partial, test_job_renders_like_embedded_with_layers_events_and_resume,
    test_partial_image_cluster_view_and_cancel)


@pytest.fixture(scope="module")
def redis_server(redis_cluster):  # overrides tests/conftest.py's for this module
    return ClusterAsServer(redis_cluster)


@pytest.fixture(scope="module")
def lightop(redis_server, tmp_path_factory):
    """One ``lightnet serve lightop`` worker (as tests/api/conftest.py's, on the cluster)."""
    w = plugin_workers(redis_server.url, tmp_path_factory.mktemp("workers"))
    name = w.start("lightop").name
    w.wait_alive(redis_server.client(), "lightop", [name])
    yield w
    w.stop_all()


@pytest.fixture(scope="module")
def http(coord):
    with coord.client() as c:
        yield c


def test_zz_no_command_crossed_a_slot(redis_cluster, tmp_path_factory):
    assert_no_cross_slot(redis_cluster, tmp_path_factory.getbasetemp())
