"""One manifest, any placement: cluster renders equal embedded ones, over a real Redis and real workers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import numpy as np
import pytest
from lightnet.distribution.keys import SessionKeys
from lightnet.io.exr import read_exr

from helpers import plugin_ops  # noqa: F401  (registers test_chunks here too)
from helpers.cluster import REPO, cluster, embedded, left_behind, manifest, max_rel_diff, settings
from helpers.scene_docs import scene_file

C = {"placement": "cluster"}

CASES = {
    "direct": ({"direct": {"op": "direct", "params": {"samples": 2}, **C}}, "direct", {}),
    "pathtrace-least-depth": ({"pt": {"op": "pathtrace", **C, "replicas": 2}}, "pt", {}),
    "pathtrace-round-robin": ({"pt": {"op": "pathtrace", **C, "replicas": 2}}, "pt", {"strategy": "round-robin"}),
    "pathtrace-shared": ({"pt": {"op": "pathtrace", **C, "replicas": 2}}, "pt", {"strategy": "shared"}),
    "photonmap": ({"pm": {"op": "photonmap", **C, "replicas": 2,
                          "params": {"map": "global", "photons": 20000, "chunk_size": 4000, "k": 20}}}, "pm", {}),
    # nested remote calls: the combine worker's compute thread asks remote direct through Redis
    "combine-nested": ({"direct": {"op": "direct", **C, "replicas": 2},
                        "pt": {"op": "pathtrace", "params": {"max_diffuse_bounces": 2}, "placement": "threads",
                               "threads": 2},
                        "sum": {"op": "combine", "inputs": ["direct", "pt"], "params": {"weights": [0.5, 1.0]}, **C}},
                       "sum", {"max_requests": 300}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_cluster_image_equals_embedded(case, pool, redis_server, tmp_path):
    nodes, out, opts = CASES[case]
    m = manifest(case.replace("-", ""), nodes, out)
    sp = scene_file(tmp_path, 32)
    st = settings()
    ref = embedded(sp, m, st)
    res, coord = cluster(redis_server.url, sp, m, st, **opts)
    assert max_rel_diff(res.image, ref) <= 1e-5
    assert res.image.mean() > 0
    assert set(res.phases) == {"session setup", "scene parsing", "lighting setup", "renderer setup", "render frame"}
    slots = coord.last_report["lighting"]
    assert len(slots) == sum(s.get("replicas", 1) for s in nodes.values() if s.get("placement") == "cluster")
    if case == "photonmap":
        assert sum(v["ran"] for v in slots.values()) == 5      # each chunk shot once, merged everywhere
    assert left_behind(redis_server.client(), coord.last_session) == []     # a session leaves nothing behind


def test_irradiance_gradients_on_the_cluster(pool, redis_server, tmp_path):
    # its pre-pass in setup() calls its input through the facade: here a proxy, from a worker
    nodes = {"direct": {"op": "direct", **C},
             "ig": {"op": "irradiance_gradients", "inputs": ["direct"], **C,
                    "params": {"a": 0.4, "M": 4, "N": 12, "batch_rays": 4096}}}
    m = manifest("igcluster", nodes, "ig")
    sp = scene_file(tmp_path, 24)
    st = settings()
    ref = embedded(sp, m, st)
    res, _ = cluster(redis_server.url, sp, m, st)
    assert max_rel_diff(res.image, ref) <= 1e-5 and res.image.mean() > 0


def test_setup_tasks_fan_out_and_merge_in_order(pool, redis_server, tmp_path):
    m = manifest("chunks", {"c": {"op": "test_chunks", "params": {"tasks": 7}, **C, "replicas": 2}}, "c")
    sp = scene_file(tmp_path, 16)
    st = settings(spp=1)
    ref = embedded(sp, m, st)
    res, coord = cluster(redis_server.url, sp, m, st)
    assert np.array_equal(res.image, ref)
    assert sum(v["ran"] for v in coord.last_report["lighting"].values()) == 7


def test_aovs_on_the_cluster(pool, redis_server, tmp_path):
    nodes = {"direct": {"op": "direct", **C}, "pt": {"op": "pathtrace", "params": {"max_diffuse_bounces": 1}},
             "sum": {"op": "combine", "inputs": ["direct", "pt"]}}
    m = manifest("aovs", nodes, "sum")
    sp = scene_file(tmp_path, 16)
    st = settings(aovs=True)
    scene_ref = embedded(sp, m, st)
    res, _ = cluster(redis_server.url, sp, m, st)
    assert max_rel_diff(res.image, scene_ref) <= 1e-5
    assert set(res.aovs) == {"direct", "pt", "sum"}
    assert np.allclose(res.aovs["direct"] + res.aovs["pt"], res.aovs["sum"], rtol=1e-9, atol=1e-12)


def test_two_networks_in_one_redis_run_side_by_side(pool, redis_server, tmp_path):
    ma = manifest("neta", {"d": {"op": "direct", **C, "replicas": 2}}, "d")
    mb = manifest("netb", {"d": {"op": "direct", "params": {"samples": 3}, **C, "replicas": 2}}, "d")
    sp = scene_file(tmp_path, 32)
    st = settings(spp=4)
    refs = {"a": embedded(sp, ma, st), "b": embedded(sp, mb, st)}
    assert not np.array_equal(refs["a"], refs["b"])
    out, errs = {}, []

    def go(tag, m):
        try:
            out[tag] = cluster(redis_server.url, sp, m, st)
        except Exception as exc:  # reported below
            errs.append(exc)
    ts = [threading.Thread(target=go, args=("a", ma)), threading.Thread(target=go, args=("b", mb))]
    for t in ts:
        t.start()
    for t in ts:
        t.join(120)
    assert not errs
    for tag in "ab":
        res, coord = out[tag]
        assert max_rel_diff(res.image, refs[tag]) <= 1e-5
        dead = redis_server.client().xrange(SessionKeys(coord.last_session).dead)
        assert dead == []          # no bundle of one network reached the other's hosts


def test_mux_service(redis_server, workers_factory, pool, tmp_path):
    w = workers_factory(redis_server.url)
    mux = w.start("mux", "--network", "muxed")
    w.wait_alive(redis_server.client(), "mux", [mux.name])
    m = manifest("muxed", {"pt": {"op": "pathtrace", "params": {"max_diffuse_bounces": 2}, **C, "replicas": 2}}, "pt")
    sp = scene_file(tmp_path, 32)
    st = settings()
    ref = embedded(sp, m, st)
    res, coord = cluster(redis_server.url, sp, m, st, mux="service")
    assert max_rel_diff(res.image, ref) <= 1e-5
    assert coord.last_report["lighting"]["pt:mux"]["worker"] == mux.name


def test_renderer_service(redis_server, workers_factory, pool, tmp_path):
    w = workers_factory(redis_server.url)
    rend = w.start("renderer", "--network", "rendered", "--threads", "2")
    w.wait_alive(redis_server.client(), "renderer", [rend.name])
    m = manifest("rendered", {"d": {"op": "direct", **C}}, "d")
    sp = scene_file(tmp_path, 32)
    st = settings()
    ref = embedded(sp, m, st)
    res, coord = cluster(redis_server.url, sp, m, st, local_renderer=None)   # auto: the service renders
    assert max_rel_diff(res.image, ref) <= 1e-5
    assert list(coord.last_report["renderers"]) == [f"renderer:{rend.name}"]
    w.stop_all()


def test_cli_render_cluster_equals_embedded(pool, redis_server, tmp_path):
    sp = scene_file(tmp_path, 32)
    mf = tmp_path / "net.yaml"
    mf.write_text("network: clinet\noutput: pt\nnodes:\n  pt:\n    op: pathtrace\n"
                  "    params: {max_diffuse_bounces: 2}\n    placement: cluster\n    replicas: 2\n")
    env = dict(os.environ, LIGHTNET_CLUSTER_OPTIONS=json.dumps({"idle_ms": 1000, "ready_timeout": 60}))
    base = [sys.executable, "-m", "lightnet.cli", "render", str(sp), "--network", str(mf), "--spp", "2", "-q",
            "--threads", "2", "--tile-size", "16"]
    for extra, out in (([], "e.exr"), (["--cluster", redis_server.url], "c.exr")):
        p = subprocess.run(base + extra + ["-o", str(tmp_path / out)], capture_output=True, text=True, timeout=120,
                           env=env, cwd=REPO)
        assert p.returncode == 0, p.stderr
    assert "render frame" in p.stdout and "lighting setup" in p.stdout
    a, _ = read_exr(tmp_path / "e.exr")
    b, _ = read_exr(tmp_path / "c.exr")
    assert a.mean() > 0 and max_rel_diff(a, b) <= 1e-5


def test_no_workers_is_a_clear_error(redis_server, tmp_path):
    from lightnet.errors import ClusterError
    m = manifest("nobody", {"d": {"op": "direct", **C}}, "d")
    sp = scene_file(tmp_path, 8)
    # database 5 of the same server: the pool's workers watch database 0 only. The message names
    # the 1.5 s timeout set here, so the test's own timeout was the one that fired.
    with pytest.raises(ClusterError, match="waited 2s for lighting setup; not ready: d:0"):
        cluster(redis_server.url.rsplit("/", 1)[0] + "/5", sp, m, settings(), ready_timeout=1.5)
