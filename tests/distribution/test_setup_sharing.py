"""Setup that scales (issue 19, item 3): a photon map's chunks and then its precomputed irradiance's
slices of sites are shared out as two rounds of setup tasks; an irradiance cache's fill rounds are
shared out; an op that exports its built state has it built by one replica and adopted by the
others. Every replica ends with exactly what ``op.setup()`` builds embedded, over a real Redis."""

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
SLICE = 8192   # sites per precomputation slice (kdtree_estimate._SLICE)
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


def _gated(ops, timeout=60.0):
    """Make each op's first precomputation slice wait until every op has taken one, so every
    replica surely runs slices (the counter hands them out to whoever asks first)."""
    gate = threading.Barrier(len(ops), timeout=timeout)
    for op in ops:
        def task(i, op=op, inner=op.run_setup_task, first=[True]):
            if op._pending is not None and first[0]:
                first[0] = False
                gate.wait()
            return inner(i)
        op.run_setup_task = task


@pytest.mark.parametrize("replicas", [2, 3])
def test_photon_precomputation_slices_shared_bit_identical(session, tmp_path, replicas):
    r, k = session
    sp = scene_file(tmp_path, 16)
    pm = {**PM, "photons": 40000, "chunk_size": 10000}
    ref, *ops = (net.nodes["pm"] for net in _nets(sp, {"pm": {"op": "photonmap", "params": pm}}, "pm",
                                                   replicas + 1))
    ref.setup()
    slices = -(-len(ref.precomputed) // SLICE)
    assert slices >= replicas            # enough slices that every replica can take one
    _gated(ops)
    reports = _replicas(r, k, ops, "pm")
    for rep in reports:
        assert rep["rounds"] == 2 and rep["tasks"] == 4 + slices
        assert rep["ran_rounds"][1] > 0            # every replica estimated some of the sites
        assert rep["built"] == rep["adopted"] == 0  # and built its own trees: no state fetched
    assert sum(rep["ran_rounds"][0] for rep in reports) == 4          # each chunk shot once
    assert sum(rep["ran_rounds"][1] for rep in reports) == slices     # each slice estimated once
    assert not r.exists(k.setup_state("pm"))
    # What travels in the second round is the sites' values, not a built state.
    values = sum(len(v) for v in r.hvals(k.setup_round("pm", 1, "results")))
    assert len(ref.precomputed) * 24 <= values < len(ref.precomputed) * 24 + 4096 * slices
    for op in ops:
        assert op.precomputed is not None and op.precomputed.tree is not None and not op.more_setup()
        assert assert_same_state(ref, op) > 20
        assert op.stats == ref.stats
        b = np.array_equal
        assert b(op.precomputed.flux, ref.precomputed.flux) and b(op.precomputed._flux_tree_order,
                                                                  ref.precomputed._flux_tree_order)


class SharedSum:
    """Not a LightOp: three setup tasks and a 'costly' finish whose result it exports, so the
    build-once path of fanout.py (export_state / import_state) is exercised on its own."""

    def __init__(self):
        self.total, self.finished, self.imported = None, 0, 0

    def setup_tasks(self):
        return 3

    def run_setup_task(self, i):
        return {"x": np.arange(4.0) + i}

    def finish_setup(self, parts):
        self.finished += 1
        self.total = np.sum([p["x"] for p in parts], axis=0)

    def export_state(self):
        return {"total": self.total}

    def import_state(self, arrays):
        self.imported += 1
        self.total = arrays["total"]


def test_exported_state_built_once_and_adopted(session):
    r, k = session
    a, b = SharedSum(), SharedSum()
    reports = _replicas(r, k, [a, b], "sum")
    assert sorted(rep["built"] for rep in reports) == [0, 1]
    assert sorted(rep["adopted"] for rep in reports) == [0, 1]
    assert a.finished + b.finished == 1 and a.imported + b.imported == 1
    assert np.array_equal(a.total, b.total) and np.array_equal(a.total, np.arange(4.0) * 3 + 3)


def test_a_dead_builder_is_replaced(session):
    r, k = session
    a = SharedSum()
    # A worker claimed the build and died before storing the state: the live replica redoes it.
    r.hset(k.setup_build("sum"), "0", f"ghost|{time.time()}")
    rep, = _replicas(r, k, [a], "sum", alive=lambda w: w != "ghost")
    assert rep["built"] == 1 and rep["adopted"] == 0 and a.finished == 1
    assert r.hget(k.setup_build("sum"), "0").decode().startswith("w0|")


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


def test_cluster_images_equal_embedded_and_setup_rounds(pool, redis_server, tmp_path):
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
    assert len(pm) == 2 and all(v["rounds"] == 2 and v["built"] == v["adopted"] == 0 for v in pm)
    assert sum(v["ran"] for v in pm) == pm[0]["tasks"]   # chunks, then the sites' slices, each once
    ig = [v for s, v in slots.items() if s.startswith("ig:")]
    assert len(ig) == 2 and ig[0]["rounds"] == ig[1]["rounds"] > 1
    assert sum(v["ran"] for v in ig) == ig[0]["tasks"]
