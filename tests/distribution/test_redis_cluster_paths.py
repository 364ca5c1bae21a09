"""Every distribution path against a real Redis Cluster (3 masters, 3 replicas, tests/helpers/
redis_cluster.py): the single-Redis tests of those paths, collected here a second time with
``redis_server`` standing for the cluster. Frames (every strategy, the mux and renderer services,
setup fan-out and rounds, blobs, groups, AOVs, two networks side by side) and the session-leftover
guards here; worker kills and poison bundles in test_redis_cluster_failures.py (without this
module's pool of workers, which would serve their sessions too), the HTTP API in
test_redis_cluster_api.py.

A command that names keys of two hash slots fails in a cluster: redis-py refuses it before sending
(RedisClusterException "... must map to the same key slot", or a cluster pipeline's multi-key DEL)
and Redis answers CROSSSLOT. The tests below would fail on the first in the test process; the last
test of the module fails on either anywhere: CROSSSLOT in any node's error statistics, or a cross-slot
refusal in any worker's or coordinator's log.
"""

from __future__ import annotations

import pytest

from helpers.redis_cluster import ClusterAsServer, assert_no_cross_slot   # fixture redis_cluster: conftest.py

# The single-Redis tests of these paths, run here against the cluster (pytest collects the imported
# functions in this module, so ``redis_server`` below is the one they get).
from distribution.test_cluster_render import (  # noqa: F401
    test_aovs_on_the_cluster, test_cluster_image_equals_embedded, test_irradiance_gradients_on_the_cluster,
    test_mux_service, test_renderer_service, test_setup_tasks_fan_out_and_merge_in_order,
    test_two_networks_in_one_redis_run_side_by_side)
from distribution.test_blobs import (  # noqa: F401
    test_a_combine_of_two_remote_nodes_sends_its_bundles_once, test_a_worker_fetches_a_blob_once_and_refuses_a_missing_one)
from distribution.test_groups import (  # noqa: F401
    test_a_grouped_gi_frame_equals_embedded_and_sends_nothing_to_internal_members)
from distribution.test_session_leftovers import (  # noqa: F401
    test_a_dead_letter_after_the_session_ended_expires, test_setup_results_are_not_written_once_the_session_ended)
from distribution.test_setup_sharing import test_cluster_images_equal_embedded_and_setup_rounds  # noqa: F401


@pytest.fixture(scope="module")
def redis_server(redis_cluster):  # overrides tests/conftest.py's for this module
    return ClusterAsServer(redis_cluster)


def test_zz_no_command_crossed_a_slot(redis_cluster, tmp_path_factory):
    """Last in the module (pytest keeps file order; the imported tests come first)."""
    assert_no_cross_slot(redis_cluster, tmp_path_factory.getbasetemp())
