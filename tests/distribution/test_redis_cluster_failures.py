"""Worker kills (a dead consumer's bundles reclaimed, a free replica's stream adopted, a session whose
coordinator died cleaned up), poison bundles and dead letters, forged (unsigned) sessions, tiles
and bundles with a cluster key, on a real Redis Cluster: the
single-Redis tests of test_failures.py collected again with ``redis_server`` standing for the
cluster (test_redis_cluster_paths.py says how). The Redis restart test stays single-Redis: a
cluster's equivalent, kill -9 of a master, is test_redis_cluster.py's failover test."""

from __future__ import annotations

import pytest

from helpers.redis_cluster import ClusterAsServer, assert_no_cross_slot   # fixture redis_cluster: conftest.py

from distribution.test_failures import (  # noqa: F401
    test_a_dead_consumers_pending_bundles_are_reclaimed, test_a_free_replicas_undelivered_bundles_are_adopted,
    test_a_session_whose_coordinator_died_is_cleaned_up_by_the_workers, test_kill_9_of_a_worker_mid_frame_loses_nothing,
    test_poison_bundles_go_to_the_dead_letter_stream_and_the_worker_keeps_serving)
from distribution.test_integrity import test_forged_sessions_tiles_and_bundles_are_refused  # noqa: F401


@pytest.fixture(scope="module")
def redis_server(redis_cluster):  # overrides tests/conftest.py's for this module
    return ClusterAsServer(redis_cluster)


def test_zz_no_command_crossed_a_slot(redis_cluster, tmp_path_factory):
    assert_no_cross_slot(redis_cluster, tmp_path_factory.getbasetemp())
