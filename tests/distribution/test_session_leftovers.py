"""Leftovers of the distribution review: writes after a session's end, a lost slot's host, a failed
setup's slot, and a worker killed in the middle of the photon fan-out."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import redis

from lightnet.distribution.codec import Header, encode
from lightnet.distribution.fanout import run_setup
from lightnet.distribution.host import OpHost
from lightnet.distribution.guard import SessionEnded, live_call
from lightnet.distribution.keys import GROUP, SessionKeys
from lightnet.distribution.link import ensure_group
from lightnet.distribution.worker import Delivery, StreamWorker
from lightnet.errors import ClusterError
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import LightOp
from lightnet.cluster import session
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.lightop_worker import LightOpSession, LightOpWorker, _Slot
from lightnet.cluster.local import wait_until
from lightnet.distribution.options import ClusterOptions

from helpers import leftover_ops
from helpers.cluster import FAST, cluster, embedded, left_behind, manifest, settings
from helpers.scene_docs import scene_file

C = {"placement": "cluster"}


class _Tasks:
    """The setup protocol of an op with three tasks (what run_setup sees of a LightOp)."""

    def setup_tasks(self) -> int:
        return 3

    def run_setup_task(self, i: int) -> dict:
        return {"v": np.array([float(i)])}

    def finish_setup(self, parts) -> None:
        self.parts = parts


def test_setup_results_are_not_written_once_the_session_ended(redis_server):
    r = redis_server.client()
    keys = SessionKeys("leftover-setup")
    r.set(keys.record, "{}")
    assert live_call(r, keys.record, "hset", keys.setup_results("n"), "0", b"x") == 1   # live: written
    r.delete(keys.record, keys.setup_results("n"))                                      # the session ends
    with pytest.raises(SessionEnded):
        live_call(r, keys.record, "hset", keys.setup_results("n"), "0", b"x")
    op = _Tasks()
    with pytest.raises(ClusterError):
        run_setup(op, r, keys, "net", "n", "w1", alive=lambda w: True)
    assert left_behind(r, "leftover-setup") == []    # no counter, claim or result came back
    # While the session lives, the fan-out works as before.
    r.set(keys.record, "{}")
    got = run_setup(op, r, keys, "net", "n", "w1", alive=lambda w: True)
    assert (got["tasks"], got["ran"], got["rounds"], got["built"]) == (3, 3, 1, 0)
    assert [p["v"][0] for p in op.parts] == [0.0, 1.0, 2.0]


def _dead_letter(r: redis.Redis, keys: SessionKeys, stream: str) -> None:
    ensure_group(r, stream, GROUP)
    r.xadd(stream, {b"b": b"garbage"})
    (_, entries), = r.xreadgroup(GROUP, "c1", {stream: ">"}, count=1)
    w = StreamWorker(r, "c1", lambda: [], lambda d: None, keys.dead, session_key=keys.record)
    w._dead_letter(Delivery(stream, entries[0][0], entries[0][1]), "undecodable")


def test_a_dead_letter_after_the_session_ended_expires(redis_server):
    r = redis_server.client()
    live, ended = SessionKeys("leftover-dead-live"), SessionKeys("leftover-dead-ended")
    r.set(live.record, "{}")
    _dead_letter(r, live, live.replica("n", 0))
    assert r.xlen(live.dead) == 1 and r.ttl(live.dead) == -1      # the session's end sets its expiry
    _dead_letter(r, ended, "t:leftover:work")                     # no record: the session is over
    assert r.xlen(ended.dead) == 1
    assert 0 < r.ttl(ended.dead) <= 24 * 3600                     # kept a day, like any ended session's


class _Stuck(LightOp):
    """An op whose compute waits until the test lets it go: stopping its host waits for it."""

    def __init__(self):
        self.name, self.inputs, self.params, self.scene = "a", [], {}, None
        self.computing, self.release = threading.Event(), threading.Event()

    def compute(self, requests):
        self.computing.set()
        self.release.wait(60)
        return np.zeros((len(requests), 3))


def test_a_lost_slots_host_is_stopped_off_the_main_tick(redis_server, tmp_path):
    r = redis_server.client()
    sp = scene_file(tmp_path, 16)
    m = manifest("lostslot", {"a": {"op": "direct", **C}, "b": {"op": "direct", **C},
                              "sum": {"op": "combine", "inputs": ["a", "b"]}}, "sum")
    s = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True).open(
        sp, m, settings())
    w = LightOpWorker(redis_server.url, name="lostslot-worker")
    op = _Stuck()
    try:
        j = LightOpSession(w, session.read(w.r, s.sid))
        j.candidates = []                                  # only the two slots below, no new claims
        lost, kept = _Slot("a", 0, s.keys.slot("a", 0)), _Slot("b", 0, s.keys.slot("b", 0))
        stream = s.keys.replica("a", 0)
        lost.host = OpHost(w.r, s.keys, m.name, "a", op, w.id, lambda: [stream]).start()
        n = 4
        req = RequestBundle(np.zeros((n, 3)), np.tile([0.0, 1.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)),
                            np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))
        r.xadd(stream, {b"b": encode(Header("request", m.name, "a", "x:1", reply_to=s.keys.reply("x")),
                                     req.arrays())})
        assert op.computing.wait(30)                       # the host is busy: its stop() must wait
        j.slots = {"a": lost, "b": kept}
        r.set(lost.key, "another-worker", px=60000)        # someone else holds it now: it is lost
        r.set(kept.key, w.id, px=100)                      # ours, about to expire unless renewed
        t = threading.Thread(target=j.tick)
        t.start()
        t.join(30)
        assert not t.is_alive(), "the tick waited for the lost slot's host to stop"
        assert lost.lost and "a" not in j.slots and "b" in j.slots
        assert r.pttl(kept.key) > 100                      # the tick went on renewing the other slot
        assert wait_until(lambda: lost.host.worker._stop.is_set(), 30, "the host being stopped")
        assert not op.release.is_set()                     # ...while its bundle is still computing
    finally:
        op.release.set()
        s.close()


def test_a_slot_whose_setup_failed_is_given_up(redis_server, tmp_path):
    r = redis_server.client()
    sp = scene_file(tmp_path, 16)
    m = manifest("failsetup", {"bad": {"op": "test_failing_setup", **C}}, "bad")
    w1 = LightOpWorker(redis_server.url, name="failsetup-1", network="failsetup")
    threading.Thread(target=w1.run, daemon=True).start()
    s = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True).open(
        sp, m, settings())
    try:
        with pytest.raises(ClusterError, match="bad:0: RuntimeError: this op cannot be set up"):
            s.wait_ready()
        # The report is written after the slot was released: a spare may take the replica over.
        assert r.get(s.keys.slot("bad", 0)) is None
        assert "bad" in w1.sessions[s.sid].failed and "bad" not in w1.sessions[s.sid].slots
        r.hdel(s.keys.ready, "bad:0")
        w2 = LightOpWorker(redis_server.url, name="failsetup-2", network="failsetup")
        threading.Thread(target=w2.run, daemon=True).start()
        try:   # the spare claims the freed slot (and its setup fails the same way)
            report = wait_until(lambda: r.hget(s.keys.ready, "bad:0"), 60, "the spare's setup report")
            assert b"failsetup-2" in report and b"cannot be set up" in report
        finally:
            w2.stop()
    finally:
        w1.stop()
        s.close()


def test_a_worker_killed_during_the_photon_fan_out_recovers(redis_server, workers_factory, tmp_path, monkeypatch):
    name = "fanoutkill"
    m = manifest(name, {"pm": {"op": "test_gated_photons", **C, "replicas": 2,
                               "params": {"map": "global", "photons": 20000, "chunk_size": 2000, "k": 20}}}, "pm")
    sp = scene_file(tmp_path, 24)
    st = settings(spp=2)
    ref = embedded(sp, m, st)                               # no gate here: the embedded reference
    r = redis_server.client()
    gate = f"t:{name}:gate"
    r.set(gate, "1", ex=300)
    monkeypatch.setenv(leftover_ops.GATE_ENV, f"{redis_server.url} {gate}")
    w = workers_factory(redis_server.url)
    procs = {p.name: p for p in (w.start("lightop", "--network", name, "--import", "helpers.leftover_ops")
                                 for _ in range(3))}        # two replicas and a spare
    w.wait_alive(r, "lightop", list(procs))
    out: dict = {}

    def render():
        try:
            out["res"] = cluster(redis_server.url, sp, m, st)[0]
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            out["error"] = exc
    t = threading.Thread(target=render)
    t.start()

    def chunk0_holder():
        for k in r.scan_iter(match=SessionKeys(f"{name}-*").setup_claims("pm")):
            v = r.hget(k, "0")
            if v:
                return k, v.decode().partition("|")[0]
    claims, holder = wait_until(chunk0_holder, 120, "a worker shooting photon chunk 0")
    results = claims.replace(b":claims", b":results")
    assert r.hget(results, "0") is None                     # mid fan-out: chunk 0 is not done
    procs[holder].kill()                                    # SIGKILL while it holds chunk 0
    assert procs[holder].wait(10) == -9
    r.delete(gate)
    t.join(180)
    assert not t.is_alive() and "error" not in out, out.get("error")
    assert np.array_equal(out["res"].image, ref)            # every chunk once, merged in order
