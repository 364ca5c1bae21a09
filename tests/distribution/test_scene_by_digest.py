"""One form of a scene, one assembly of a frame, no CLI output from the core ("One house", item 2).

A session given a scene already stored (a ``StoredScene``: its hash and the loaded scene) publishes
that hash without reading or hashing a scene file; a path is stored once. ``render_frame`` in
sink-only mode keeps no image and hands every tile to the sink exactly once. Notices go to the log
(once) and to stderr only when a caller asks, as the CLI does."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest

import lightnet.cluster.frames as frames
import lightnet.cluster.scenestore as scenestore
import lightnet.scene.dependencies as dependencies
from lightnet.cluster import session
from lightnet.cluster.frames import FrameDispatcher, render_on_cluster, stderr_notice
from lightnet.cluster.scenestore import StoredScene, store_scene
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import ClusterError
from lightnet.render import Renderer, make_tiles
from lightnet.scene import load_scene

from helpers.cluster import FAST, manifest, settings
from helpers.scene_docs import scene_file

# no cluster node: the frame needs no lightop worker; the coordinator renders it in-process
LOCAL = {"pt": {"op": "pathtrace", "params": {"max_diffuse_bounces": 2}}}


def _counting(calls: Counter, name: str, fn):
    def wrapper(*a, **kw):
        calls[name] += 1
        return fn(*a, **kw)
    return wrapper


@pytest.fixture
def counted(monkeypatch):
    """Counts of the calls that read or hash scene files, wherever the cluster code looks them up."""
    calls: Counter = Counter()
    files, digest = dependencies.scene_files, dependencies.digest
    for mod in (dependencies, scenestore):
        monkeypatch.setattr(mod, "scene_files", _counting(calls, "scene_files", files))
        monkeypatch.setattr(mod, "digest", _counting(calls, "digest", digest))
    monkeypatch.setattr(scenestore, "store_scene", _counting(calls, "store_scene", scenestore.store_scene))
    return calls


def _published_digest(r, sid: str) -> str:
    return session.read(r, sid).scene


def test_a_stored_scene_is_published_by_its_hash_and_no_scene_file_is_read(redis_server, tmp_path, counted):
    sp = scene_file(tmp_path, 16)
    r = redis_server.client()
    d = store_scene(r, sp)   # as the upload intake stores a job's scene, before any frame
    stored = StoredScene(d, load_scene(sp))
    counted.clear()
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    m, st = manifest("bydigest", LOCAL, "pt"), settings(spp=1)
    s = coord.open(stored, m, st)
    try:
        assert _published_digest(r, s.sid) == d
        assert s.scene is stored.scene
        s.wait_ready()
        res = s.render_frame()
        assert res.image.shape == (16, 16, 3) and res.image.any()
    finally:
        s.close()
    assert dict(counted) == {}, "a session of a stored scene read or hashed scene files"
    # the other form, a path: stored once (read and hashed once), then the same hash published
    s = coord.open(sp, m, st)
    try:
        assert _published_digest(r, s.sid) == d
    finally:
        s.close()
    assert (counted["store_scene"], counted["scene_files"], counted["digest"]) == (1, 1, 1)


def test_a_stored_scene_must_be_in_the_store_and_named_by_a_hash(redis_server, tmp_path):
    scene = load_scene(scene_file(tmp_path, 16))
    with pytest.raises(ClusterError, match="scene hash: expected 64 hex digits"):
        StoredScene("not-a-hash", scene)
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    with pytest.raises(ClusterError, match=r"scene 0{12}: not in Redis"):
        coord.open(StoredScene("0" * 64, scene), manifest("gone", LOCAL, "pt"), settings(spp=1))


def test_sink_only_frames_keep_no_image_and_give_every_tile_to_the_sink_once(redis_server, tmp_path):
    sp = scene_file(tmp_path, 40)   # 40 = 2 full tiles of 16 and one of 8 each way: 9 tiles
    st = settings(spp=2, tile=16, aovs=True)
    coord = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, manifest("sinkonly", LOCAL, "pt"), st)
    try:
        s.wait_ready()
        tiles = make_tiles(40, 40, 16)
        got: Counter = Counter()
        image, aovs, seen = np.zeros((40, 40, 3)), {}, []

        def sink(res, done, total):
            got[res.tile.index] += 1
            seen.append((done, total))
            Renderer.place(image, aovs, res)
        res = s.render_frame(sink, assemble=False)
        assert res.image is None and res.aovs == {}
        assert got == Counter({t.index: 1 for t in tiles})
        assert seen == [(i + 1, len(tiles)) for i in range(len(tiles))]
        assert res.samples == 40 * 40 * 2 and res.rays > 0
        # the tiles the sink got make the frame an assembling render_frame returns, pixel for pixel
        full = s.render_frame()
        assert np.array_equal(image, full.image)
        assert set(aovs) == set(full.aovs) == {"pt"} and np.array_equal(aovs["pt"], full.aovs["pt"])
        # a resumed job's frame: only the missing tiles, each once
        got.clear()
        res = s.render_frame(lambda r, n, t: got.update([r.tile.index]), only={0, 4, 8}, assemble=False)
        assert res.image is None and got == Counter({0: 1, 4: 1, 8: 1})
        with pytest.raises(ValueError, match="needs a progress callback"):
            s.render_frame(None, assemble=False)
    finally:
        s.close()


def test_notices_go_to_the_log_once_and_to_stderr_only_when_asked(redis_server, tmp_path, capsys, caplog):
    sp = scene_file(tmp_path, 16)
    m, st = manifest("quiet", LOCAL, "pt"), settings(spp=1)
    s = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True).open(sp, m, st)
    try:
        with caplog.at_level(logging.WARNING, logger="lightnet.coordinator"):
            s._say("no live worker serves node pt (for 3s)")
    finally:
        s.close()
    assert capsys.readouterr().err == ""
    assert [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "lightnet.coordinator"] == [
        (logging.WARNING, "no live worker serves node pt (for 3s)")]
    assert s.report["notices"] == ["no live worker serves node pt (for 3s)"]
    # a sink of the caller's (the CLI's stderr) gets it; the log then keeps it at INFO, so logging's
    # last-resort handler (no logging configured, as in the CLI) does not print it a second time
    said: list = []
    caplog.clear()
    s = FrameDispatcher(redis_server.url, ClusterOptions(**FAST), local_renderer=True,
                        notice=said.append).open(sp, m, st)
    try:
        with caplog.at_level(logging.INFO, logger="lightnet.coordinator"):
            s._say("asked for")
    finally:
        s.close()
    assert said == ["asked for"]
    assert [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "lightnet.coordinator"] == [
        (logging.INFO, "asked for")]


def test_the_cli_entry_point_asks_for_notices_on_stderr(redis_server, tmp_path, monkeypatch):
    sp = scene_file(tmp_path, 16)
    seen = {}

    def render(self, scene, manifest, settings, progress=None):
        seen.update(notice=self.notice, digest=scene.digest, scene=scene.scene)
        return frames.RenderResult(None, {}, 0.0, 0, 0, 0, {"session setup": 0.0})
    monkeypatch.setattr(FrameDispatcher, "render", render)
    scene = load_scene(sp)
    res = render_on_cluster(redis_server.url, scene, manifest("cli", LOCAL, "pt"), settings(spp=1), sp)
    assert seen["notice"] is stderr_notice
    assert seen["scene"] is scene   # the CLI's loaded scene, not loaded again
    assert seen["digest"] == store_scene(redis_server.client(), sp)
    assert res.phases["session setup"] > 0.0   # storing the scene counts as session setup


def test_a_jobs_frame_reads_its_scene_once_and_assembles_its_image_once(redis_server, tmp_path, counted,
                                                                       monkeypatch):
    import lightnet.jobs.runner as runner
    from lightnet.jobs.images import read_final
    from lightnet.jobs.limits import Limits
    from lightnet.jobs.store import JobSpec, JobStore

    r = redis_server.client()
    sp = scene_file(tmp_path, 32)
    d = scenestore.put_files(r, {"scene.yaml": sp.read_bytes()}, "scene.yaml")   # as the upload intake does
    counted.clear()
    for name in ("assemble", "load_scene"):
        monkeypatch.setattr(runner, name, _counting(counted, name, getattr(runner, name)))
    monkeypatch.setattr(Renderer, "place", staticmethod(_counting(counted, "place", Renderer.place)))
    st = JobStore(r)
    jid = st.create(JobSpec(scene=d, network="byjob", manifest={"network": "byjob", "output": "pt", "nodes": LOCAL},
                            spp=1, tile_size=16, aovs=True, nodes=[{"name": "pt"}]), Limits())
    jr = runner.JobRunner(redis_server.url, tmp_path / "data", concurrency=1, render_threads=2).start()
    try:
        deadline = time.monotonic() + 120
        while st.get(jid)["state"] not in ("done", "failed", "cancelled") and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        jr.stop()
    job = st.get(jid)
    assert job["state"] == "done", job
    # one fetch (its copy checked against the hash once) and one load; nothing stores or re-reads
    # the files to learn the hash the job names; the image is built once, from the stored tiles
    assert dict(counted) == {"digest": 1, "load_scene": 1, "assemble": 1}
    image, aovs = read_final(tmp_path / "data", jid)
    assert image.shape == (32, 32, 3) and image.any() and set(aovs) == {"pt"}


def test_the_cli_says_a_notice_once(redis_server, tmp_path):
    net = tmp_path / "net.yaml"
    net.write_text("network: cli-once\noutput: pt\nnodes:\n  pt: {op: pathtrace, placement: cluster}\n")
    env = dict(os.environ, LIGHTNET_CLUSTER_OPTIONS=json.dumps({"no_worker_timeout": 2.0}))
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene_file(tmp_path, 16)), "--network",
                        str(net), "--cluster", redis_server.url, "--spp", "1", "-o", str(tmp_path / "o.exr")],
                       capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 2, p.stderr
    said = [ln for ln in p.stderr.splitlines() if "no live worker serves node pt (for" in ln]
    assert len(said) == 1 and said[0].startswith("lightnet: warning: "), p.stderr
