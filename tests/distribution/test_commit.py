"""A worker's commit: the reply is written first (XADD), then the bundle acked and deleted in one
round trip; a reply that cannot be written leaves the bundle pending (it is redone), and a late
reply recreates no stream. (A worker dying between the two leaves the reply written and the bundle
pending: it is redone and the caller keeps the first reply, test_transport's duplicate test.)"""

from __future__ import annotations

import redis

from lightnet.distribution.keys import GROUP
from lightnet.distribution.link import ensure_group
from lightnet.distribution.worker import Delivery, StreamWorker


def _one_delivery(r: redis.Redis, stream: str) -> Delivery:
    ensure_group(r, stream, GROUP)
    r.xadd(stream, {b"b": b"work"})
    (_, entries), = r.xreadgroup(GROUP, "c1", {stream: ">"}, count=1)
    eid, fields = entries[0]
    return Delivery(stream, eid, fields)


def _worker(r: redis.Redis, dead: str) -> StreamWorker:
    return StreamWorker(r, "c1", lambda: [], lambda d: None, dead)


def test_late_reply_is_dropped_without_recreating_its_stream(redis_server):
    r = redis_server.client()
    d = _one_delivery(r, "t:commit:work1")
    w = _worker(r, "t:commit:dead1")
    w._commit(d, ("t:commit:gone-reply", b"payload"))
    assert not r.exists("t:commit:gone-reply")       # the caller deleted it: nothing comes back
    assert r.xpending("t:commit:work1", GROUP)["pending"] == 0 and r.xlen("t:commit:work1") == 0
    ensure_group(r, "t:commit:reply", "caller")
    d2 = _one_delivery(r, "t:commit:work1")
    w._commit(d2, ("t:commit:reply", b"payload"))
    assert r.xlen("t:commit:reply") == 1


def test_a_failing_reply_write_does_not_ack(redis_server):
    r = redis_server.client()
    d = _one_delivery(r, "t:commit:work2")
    r.set("t:commit:wrongtype", "a string, not a stream")
    _worker(r, "t:commit:dead2")._commit(d, ("t:commit:wrongtype", b"payload"))
    # The reply could not be written, so the bundle stays pending: it will be reclaimed and redone.
    assert r.xpending("t:commit:work2", GROUP)["pending"] == 1 and r.xlen("t:commit:work2") == 1
