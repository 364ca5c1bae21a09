"""The cluster harness itself (lightnet.cluster.local): what it starts is up when it says so,
gone when it is done, and a process that cannot start fails the wait at once, quoting its log."""

from __future__ import annotations

import pytest

from lightnet.distribution.keys import worker_alive
from lightnet.errors import ClusterError
from lightnet.cluster.local import LocalCluster


def test_a_local_cluster_is_up_inside_and_gone_after():
    with LocalCluster(workers=2) as c:
        r = c.redis.client()
        assert all(r.exists(worker_alive("lightop", p.name)) for p in c.workers.procs)
        procs = [c.redis.proc, *c.workers.procs]
        assert all(p.poll() is None for p in procs)
    assert all(p.poll() is not None for p in procs)


def test_a_worker_that_cannot_start_fails_the_wait_with_its_log(redis_server, workers_factory):
    w = workers_factory(redis_server.url)
    p = w.start("lightop", "--no-such-option")
    with pytest.raises(ClusterError, match="unrecognized arguments: --no-such-option"):
        w.wait_alive(redis_server.client(), "lightop", [p.name], timeout=60)
