"""Issue 23, item 2: job records read from Redis are not trusted. A forged queue entry whose id is a
path (``../../../x``) is dropped and writes nothing outside the data directory; a forged record
whose spec skips a limit (spp 1e9) fails naming the limit before any work; with a cluster key an
unsigned record is not a job at all. Real jobs beside them finish. A real JobRunner on a real
redis-server."""

from __future__ import annotations

import json
import time
from dataclasses import asdict

import pytest

import lightnet.cluster.scenestore as scenestore
from lightnet.distribution import integrity, keys
from lightnet.distribution.keys import JobKeys
from lightnet.errors import LightnetError
from lightnet.jobs.images import final_path
from lightnet.jobs.limits import Limits
from lightnet.jobs.runner import JobRunner
from lightnet.jobs.store import TERMINAL, JobSpec, JobStore

from helpers.jobs import drain
from helpers.scene_docs import scene_file

KEY = "records-key-of-23-" + "0123456789abcdef"
NET = {"network": "rec23", "output": "d", "nodes": {"d": {"op": "direct"}}}


def _spec(r, tmp_path, **over) -> JobSpec:
    sp = scene_file(tmp_path, 16)
    d = scenestore.put_files(r, {"scene.yaml": sp.read_bytes()}, "scene.yaml")
    return JobSpec(**{**dict(scene=d, network="rec23", manifest=NET, spp=1, tile_size=16, nodes=[{"name": "d"}]),
                      **over})


def _forge(r, jid: str, spec: JobSpec, score: float = -1.0) -> None:
    """A job record and queue entry written straight into Redis, as anyone with write access can."""
    r.hset(JobKeys(jid).record, mapping={"spec": json.dumps(asdict(spec)), "state": "queued", "reason": "",
                                         "created": repr(time.time()), "score": repr(score), "tiles_total": "0",
                                         "phases": "{}", "requests": "{}", "attempts": "[]", "session": ""})
    r.zadd(keys.JOBS_INDEX, {jid: time.time()})
    r.zadd(keys.JOBS_QUEUE, {jid: score})   # ahead of every real job


def _wait(st: JobStore, jid: str, timeout: float = 60) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = st.get(jid)
        if j is not None and j["state"] in TERMINAL:
            return j
        time.sleep(0.05)
    raise AssertionError(f"job {jid}: {st.get(jid)} after {timeout}s")


@pytest.fixture
def store(redis_server, monkeypatch):
    monkeypatch.delenv(integrity.ENV_KEY, raising=False)
    monkeypatch.delenv(integrity.ENV_KEY_FILE, raising=False)
    st = JobStore(redis_server.client())
    drain(st)
    yield st
    drain(st)


def _runner(redis_server, data) -> JobRunner:
    return JobRunner(redis_server.url, data, concurrency=1, render_threads=2, limits=Limits()).start()


def test_a_path_as_job_id_is_dropped_and_writes_nothing_outside(redis_server, store, tmp_path):
    r = store.r
    data = tmp_path / "a" / "b" / "data"
    evil = "../../../x"
    _forge(r, evil, _spec(r, tmp_path))
    real = store.create(_spec(r, tmp_path), Limits())
    jr = _runner(redis_server, data)
    try:
        assert _wait(store, real)["state"] == "done"
    finally:
        jr.stop()
    images = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("image.exr"))
    assert images == [final_path(data, real).relative_to(tmp_path)], images
    assert final_path(data, real).is_relative_to(data.resolve())
    assert r.zscore(keys.JOBS_QUEUE, evil) is None and not r.sismember(keys.JOBS_RUNNING, evil)
    assert store.get(evil) is None
    with pytest.raises(LightnetError, match="job id"):
        final_path(data, evil)


def test_a_forged_spec_past_a_limit_fails_naming_it(redis_server, store, tmp_path):
    r = store.r
    forged = "j-" + "f" * 16
    _forge(r, forged, _spec(r, tmp_path, spp=10**9))
    jr = _runner(redis_server, tmp_path / "data")
    try:
        j = _wait(store, forged, timeout=30)   # the old runner rendered 1e9 samples per pixel here
    finally:
        jr.stop()
    assert j["state"] == "failed" and "max_spp" in j["reason"], j
    assert not final_path(tmp_path / "data", forged).exists()


def test_the_pixel_samples_cap_is_checked_at_submit_and_in_the_runner(redis_server, store, tmp_path):
    small = Limits(max_pixel_samples=16 * 16 * 3)
    with pytest.raises(LightnetError, match="max_pixel_samples"):
        store.create(_spec(store.r, tmp_path, spp=4, width=16, height=16), small)
    forged = "j-" + "e" * 16
    _forge(store.r, forged, _spec(store.r, tmp_path, spp=4))   # width 0: the scene's 16x16
    jr = JobRunner(redis_server.url, tmp_path / "data", concurrency=1, render_threads=2, limits=small).start()
    try:
        j = _wait(store, forged, timeout=30)
    finally:
        jr.stop()
    assert j["state"] == "failed" and "max_pixel_samples" in j["reason"], j


def test_with_a_cluster_key_an_unsigned_record_is_not_a_job(redis_server, store, tmp_path, monkeypatch):
    monkeypatch.setenv(integrity.ENV_KEY, KEY)
    r = store.r
    forged = "j-" + "d" * 16
    _forge(r, forged, _spec(r, tmp_path))
    assert store.get(forged) is None          # unsigned: not shown, not driven
    real = store.create(_spec(r, tmp_path), Limits())
    assert r.hget(JobKeys(real).record, "sig")  # signed, bound to its id, spec and queue place
    # the signature covers the spec: a signed record altered in Redis is not a job either
    altered = "j-" + "c" * 16
    h = r.hgetall(JobKeys(real).record)
    r.hset(JobKeys(altered).record, mapping={**h, b"spec": h[b"spec"].replace(b'"spp": 1', b'"spp": 2')})
    assert store.get(altered) is None
    jr = _runner(redis_server, tmp_path / "data")
    try:
        assert _wait(store, real)["state"] == "done"
    finally:
        jr.stop()
    assert not final_path(tmp_path / "data", forged).exists()
    assert r.hget(JobKeys(forged).record, "state") == b"queued"   # never taken up: dropped from the queue
    assert r.zscore(keys.JOBS_QUEUE, forged) is None and not r.sismember(keys.JOBS_RUNNING, forged)
    r.delete(JobKeys(forged).record, JobKeys(altered).record)
