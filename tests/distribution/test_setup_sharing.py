"""Setup that scales (issue 19, item 3): a photon map's kd-tree and precomputed irradiance are built
by one replica and adopted by the others; an irradiance cache's fill rounds are shared out. Every
replica ends with exactly what ``op.setup()`` builds embedded, over a real Redis."""

from __future__ import annotations

import threading
import time
import uuid

import numpy as np
import pytest
from lightnet.distribution.fanout import run_setup
from lightnet.distribution.keys import SessionKeys
from lightnet.lighting.irradiance.records import Records
from lightnet.network import build_network
from lightnet.scene import load_scene

from helpers.cluster import cluster, embedded, manifest, settings
from helpers.scene_docs import scene_file

C = {"placement": "cluster", "replicas": 2}
PM = {"map": "global", "photons": 12000, "chunk_size": 3000, "k": 20, "precompute": True, "precompute_stride": 4}
IG = {"a": 0.4, "M": 4, "N": 12, "batch_rays": 4096}


def _arrays(o, prefix: str = "") -> dict[str, np.ndarray]:
    """Every array and number an op's setup left, walking the map / precomputation / tree objects."""
    out: dict[str, np.ndarray] = {}
    for k, v in vars(o).items():
        if k in ("scene", "inputs", "warnings", "_lock", "ctx", "params") or k.startswith("_fill"):
            continue
        if isinstance(v, np.ndarray):
            out[prefix + k] = v
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[prefix + k] = np.array(v)
        elif isinstance(v, dict) and k == "_trees":
            for a, t in v.items():
                out.update(_arrays(t, f"{prefix}{k}[{a}]."))
        elif type(v).__module__.startswith("lightnet.lighting") and hasattr(v, "__dict__"):
            out.update(_arrays(v, prefix + k + "."))
    return out


def assert_same_state(a, b) -> int:
    A, B = _arrays(a), _arrays(b)
    assert A.keys() == B.keys()
    for k in A:
        assert A[k].dtype == B[k].dtype and A[k].shape == B[k].shape and np.array_equal(A[k], B[k]), k
    return len(A)


@pytest.fixture()
def session(redis_server):
    """A session record (live_call writes only while it exists) and its keys; deleted after."""
    r = redis_server.client()
    k = SessionKeys(f"share-{uuid.uuid4().hex[:8]}")
    r.set(k.record, "{}")
    yield r, k
    for key in r.scan_iter(match=k.prefix + "*"):
        r.delete(key)


def _nets(sp, nodes, out, copies):
    scene = load_scene(sp)
    m = manifest("share", nodes, out)
    nets = [build_network(m, scene, seed=3) for _ in range(copies)]
    for net in nets:
        for name in m.order():
            if name != out:
                net.nodes[name].setup()
    return nets


def _replicas(r, k, ops, node, alive=lambda w: True):
    reports, errors = {}, []

    def go(i, op):
        try:
            reports[i] = run_setup(op, r, k, "share", node, f"w{i}", alive)
        except Exception as exc:   # reported by the assertion below
            errors.append(exc)
    ts = [threading.Thread(target=go, args=(i, op)) for i, op in enumerate(ops)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(120)
    assert not errors, errors
    return [reports[i] for i in range(len(ops))]


def test_photon_map_built_once_and_adopted_bit_identical(session, tmp_path):
    r, k = session
    sp = scene_file(tmp_path, 16)
    ref, a, b = (net.nodes["pm"] for net in _nets(sp, {"pm": {"op": "photonmap", "params": PM}}, "pm", 3))
    ref.setup()
    reports = _replicas(r, k, [a, b], "pm")
    assert sorted(rep["built"] for rep in reports) == [0, 1]          # one replica built the tree
    assert sorted(rep["adopted"] for rep in reports) == [0, 1]        # the other fetched it
    assert sum(rep["ran"] for rep in reports) == 4                    # each chunk shot once
    assert a.precomputed is not None and a.precomputed.tree is not None
    assert assert_same_state(ref, a) > 20 and assert_same_state(ref, b)
    assert a.stats == b.stats == ref.stats


def test_a_dead_builder_is_replaced(session, tmp_path):
    r, k = session
    sp = scene_file(tmp_path, 16)
    ref, a = (net.nodes["pm"] for net in _nets(sp, {"pm": {"op": "photonmap", "params": PM}}, "pm", 2))
    ref.setup()
    # A worker claimed the build and died before storing the state: the live replica redoes it.
    r.hset(k.setup_build("pm"), "0", f"ghost|{time.time()}")
    rep, = _replicas(r, k, [a], "pm", alive=lambda w: w != "ghost")
    assert rep["built"] == 1 and rep["adopted"] == 0
    assert r.hget(k.setup_build("pm"), "0").decode().startswith("w0|")
    assert_same_state(ref, a)


def test_irradiance_fill_rounds_shared_and_identical(session, tmp_path):
    r, k = session
    sp = scene_file(tmp_path, 24)
    nodes = {"direct": {"op": "direct"}, "ig": {"op": "irradiance_gradients", "inputs": ["direct"], "params": IG}}
    ref, a, b = (net.nodes["ig"] for net in _nets(sp, nodes, "ig", 3))
    ref.setup()
    reports = _replicas(r, k, [a, b], "ig")
    rounds = reports[0]["rounds"]
    assert rounds == ref.stats["fill_iterations"] > 1 and reports[1]["rounds"] == rounds
    assert reports[0]["tasks"] == reports[1]["tasks"] > rounds            # rounds were cut into tasks
    assert reports[0]["ran"] > 0 and reports[1]["ran"] > 0                # and both replicas ran some
    assert reports[0]["ran"] + reports[1]["ran"] == reports[0]["tasks"]   # each exactly once
    assert len(ref.cache) > 50
    for op in (a, b):
        for f in Records.FIELDS:
            assert np.array_equal(getattr(op.cache.records, f), getattr(ref.cache.records, f)), f
        assert_same_state(ref.cache, op.cache)   # the frozen octrees too
        assert op._ready and op.setup_tasks() == 0


def test_cluster_images_equal_embedded_and_one_build(pool, redis_server, tmp_path):
    nodes = {"direct": {"op": "direct", **C},
             "pm": {"op": "photonmap", **C, "params": {**PM, "exclude_direct": True}},
             "gather": {"op": "combine", "inputs": ["direct", "pm"]},
             "ig": {"op": "irradiance_gradients", "inputs": ["gather"], **C, "params": IG},
             "total": {"op": "combine", "inputs": ["direct", "ig"]}}
    m = manifest("sharing", nodes, "total")
    sp = scene_file(tmp_path, 24)
    st = settings()
    ref = embedded(sp, m, st)
    res, coord = cluster(redis_server.url, sp, m, st)
    assert np.array_equal(res.image, ref) and res.image.mean() > 0
    slots = coord.last_report["lighting"]
    pm = [v for s, v in slots.items() if s.startswith("pm:")]
    assert len(pm) == 2 and sum(v["built"] for v in pm) == 1 and sum(v["adopted"] for v in pm) == 1
    ig = [v for s, v in slots.items() if s.startswith("ig:")]
    assert len(ig) == 2 and ig[0]["rounds"] == ig[1]["rounds"] > 1
    assert sum(v["ran"] for v in ig) == ig[0]["tasks"]
