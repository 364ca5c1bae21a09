"""JobStore.hand_back in its three cases: the shutting-down coordinator still holds the job's lease,
its lease expired, or another coordinator took the job over (the lease is that one's)."""

from __future__ import annotations

from lightnet.distribution.keys import JOBS_QUEUE, JOBS_RUNNING, JobKeys
from lightnet.jobs.store import JobSpec, JobStore
from lightnet.jobs.limits import Limits

from helpers.coordinator import preset
from helpers.jobs import drain


def _rendering_job(store: JobStore, owner: str) -> str:
    drain(store)  # leave no earlier test's job in the way
    jid = store.create(JobSpec(scene="0" * 64, network="direct", manifest=preset("direct")), Limits())
    assert store.claim(owner, 60000) == jid
    assert store.set_state(jid, "rendering", owner=owner) == 1
    return jid


def test_hand_back_while_holding_the_lease_queues_the_job_again(redis_server):
    r = redis_server.client()
    store = JobStore(r)
    jid = _rendering_job(store, "coord-a")
    assert store.hand_back(jid, "coord-a") is True
    assert r.get(JobKeys(jid).lease) is None and not r.sismember(JOBS_RUNNING, jid)
    assert r.zscore(JOBS_QUEUE, jid) is not None and store.get(jid)["state"] == "queued"
    assert store.claim("coord-b", 60000) == jid  # another coordinator resumes it at once
    store.cancel(jid)


def test_hand_back_after_the_lease_expired_queues_the_job_again(redis_server):
    r = redis_server.client()
    store = JobStore(r)
    jid = _rendering_job(store, "coord-a")
    r.delete(JobKeys(jid).lease)  # expired while coord-a shut down
    assert store.hand_back(jid, "coord-a") is True
    assert r.zscore(JOBS_QUEUE, jid) is not None and store.get(jid)["state"] == "queued"
    store.cancel(jid)


def test_hand_back_leaves_a_job_another_coordinator_took_over_alone(redis_server):
    r = redis_server.client()
    store = JobStore(r)
    jid = _rendering_job(store, "coord-a")
    r.delete(JobKeys(jid).lease)                       # coord-a stalled past its lease
    assert store.recover() == [jid]
    assert store.claim("coord-b", 60000) == jid
    assert store.set_state(jid, "rendering", owner="coord-b") == 1
    assert store.hand_back(jid, "coord-a") is False    # coord-a shuts down late
    assert r.get(JobKeys(jid).lease) == b"coord-b" and r.sismember(JOBS_RUNNING, jid)
    assert r.zscore(JOBS_QUEUE, jid) is None and store.get(jid)["state"] == "rendering"
    store.cancel(jid)


def test_hand_back_of_a_finished_job_queues_nothing(redis_server):
    r = redis_server.client()
    store = JobStore(r)
    jid = _rendering_job(store, "coord-a")
    assert store.set_state(jid, "failed", owner="coord-a", reason="test") == 1
    assert store.hand_back(jid, "coord-a") is False
    assert r.get(JobKeys(jid).lease) is None and not r.sismember(JOBS_RUNNING, jid)
    assert r.zscore(JOBS_QUEUE, jid) is None and store.get(jid)["state"] == "failed"


def test_a_mux_services_stats_are_not_counted_again_as_the_nodes_requests(redis_server, tmp_path):
    """With ``mux: service`` the mux worker publishes "node:mux" counters for the requests it passes
    on to the replicas, which count them too: a node's requests are its replicas' only."""
    import json
    import time

    from lightnet.distribution.keys import SessionKeys
    from lightnet.distribution.options import ClusterOptions
    from lightnet.network.manifest import parse_manifest
    from lightnet.render import RenderSettings
    from lightnet.cluster import session
    from lightnet.cluster.stats import ClusterSampler
    from lightnet.jobs.runner import JobRunner

    r = redis_server.client()
    m = parse_manifest({"network": "muxed", "output": "pt", "nodes": {
        "pt": {"op": "pathtrace", "placement": "cluster", "replicas": 2}}}, "test")
    sid = session.new_session_id("muxed")
    rec = session.make_record(sid, m, "0" * 64, RenderSettings(spp=1), ClusterOptions(mux="service"))
    session.publish(r, rec, m, 60_000)
    at = time.time() + 3600  # written "after the frame ended": _node_requests takes them at once
    r.hset(SessionKeys(sid).stats, mapping={
        "pt:0": json.dumps({"requests": 30, "bundles": 3, "in_flight": 1, "at": at}),
        "pt:1": json.dumps({"requests": 12, "bundles": 2, "in_flight": 0, "at": at}),
        "pt:mux": json.dumps({"requests": 42, "bundles": 5, "in_flight": 1, "at": at})})
    try:
        node = next(s for s in ClusterSampler(r).snapshot()["sessions"] if s["session"] == sid)["nodes"][0]
        assert (node["name"], node["requests"], node["in_flight"]) == ("pt", 42, 1)
        runner = JobRunner(redis_server.url, tmp_path)  # not started: no threads, no job taken
        assert runner._node_requests(sid, {"pt": 8}, m) == {"pt": 50}  # 8 from an earlier attempt
    finally:
        session.end(r, sid)
