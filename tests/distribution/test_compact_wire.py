"""The compact wire (issue 19, item 2): a bundle carries only the fields its node's op reads, in
float32 where that is the wire's precision, and every node rounds the same way in every process,
so cluster images still equal embedded ones bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from lightnet.distribution.channel import Channel
from lightnet.distribution.codec import (MATERIAL_U2, SAMPLE_BASE, SAMPLE_DELTA, Header, decode, encode,
                                         request_arrays, wire_request_arrays)
from lightnet.distribution.host import OpHost
from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.link import ensure_group
from lightnet.distribution.target import StreamTarget
from lightnet.errors import ClusterError, CodecError
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import LightOp, NodeContext
from lightnet.lighting.registry import get_op, op_names
from lightnet.network.builder import build_network, node_reads
from lightnet.scene import load_scene

from helpers.cluster import cluster, embedded, manifest, settings
from helpers.scene_docs import scene_doc, scene_file, write_scene

C = {"placement": "cluster"}
OLD_REQUEST, OLD_REPLY = 84, 24     # bytes per row before: 3 x 3 float64, int32, uint64; 3 float64


def _requests(scene, n: int, seed: int = 0) -> RequestBundle:
    """``n`` valid requests on the scene's floor-ish box interior (unit normals, in range)."""
    g = np.random.default_rng(seed)
    lo, hi = scene.bbox
    p = lo + (hi - lo) * g.uniform(0.2, 0.8, (n, 3))
    nrm = np.tile([0.0, 1.0, 0.0], (n, 1))
    return RequestBundle(p, nrm, nrm.copy(), np.zeros(n, np.int32), np.arange(n, dtype=np.uint64) + 17)


@pytest.fixture
def wire(redis_server, tmp_path):
    """(redis, keys, scene, channel): a channel of a session of its own (nothing else serves it)."""
    r = redis_server.client()
    keys = SessionKeys(f"wire-{tmp_path.name[-12:]}")
    r.set(keys.record, "{}")
    scene = load_scene(scene_file(tmp_path, 16))
    ch = Channel(r, keys, "wire", reply_timeout=30)
    yield r, keys, scene, ch
    ch.close()


def _op(scene, op: str, params: dict | None = None) -> LightOp:
    m = manifest("wire", {"n": {"op": op, "params": params or {}}}, "n")
    net = build_network(m, scene)
    net.setup()
    return net.nodes["n"]


# (a) ----------------------------------------------------------------------------------------------

BUILTIN_READS = {"direct": {"position", "normal", "material", "sample_id"},
                 "pathtrace": {"position", "normal", "wo", "material", "sample_id"},
                 "photonmap": {"position", "normal", "material"},
                 "irradiance_gradients": {"position", "normal", "material", "sample_id"},
                 "combine": set()}


def test_every_builtin_op_declares_what_it_reads():
    for name in op_names():
        cls = get_op(name)
        if cls.__module__.startswith("lightnet."):
            assert "READS" in vars(cls), f"builtin op {name} declares no READS"
            assert set(cls.READS) <= set(RequestBundle.FIELDS)
    for name, reads in BUILTIN_READS.items():
        assert set(get_op(name).READS) == reads, name
    # a combine reads what its inputs read, from the manifest alone (a caller's proxy sees no op)
    m = manifest("u", {"d": {"op": "direct"}, "pm": {"op": "photonmap", "params": {"photons": 10}},
                       "s": {"op": "combine", "inputs": ["d", "pm"]}}, "s")
    assert node_reads(m, ["pm"]) == {"position", "normal", "material"}
    assert node_reads(m, ["s"]) == BUILTIN_READS["direct"]


@pytest.mark.parametrize("op", ["direct", "pathtrace", "photonmap"])
def test_a_bundle_encoded_for_an_op_carries_only_its_fields_in_float32(wire, op):
    r, keys, scene, ch = wire
    stream = keys.replica(op, 0)
    ensure_group(r, stream, "g")
    reads = get_op(op).READS
    t = StreamTarget(ch, stream, op, reads=reads)
    t.submit(_requests(scene, 8))
    (_, fields), = r.xrange(stream)
    msg = decode(fields[b"b"])
    assert set(request_arrays(msg, needs=reads)) == set(reads)
    # points and directions in float32; the integer fields narrowed losslessly (test below)
    narrowed = {"sample_id": {SAMPLE_BASE, SAMPLE_DELTA}, "material": {MATERIAL_U2}}
    assert set(msg.arrays) == {n for f in reads for n in narrowed.get(f, {f})}
    for f in set(reads) - set(narrowed):
        assert msg.arrays[f].dtype == np.dtype(RequestBundle.WIRE[f]).newbyteorder("<"), f
    assert msg.arrays["position"].dtype.str == "<f4"


def _wire_roundtrip(arrays):
    msg = decode(encode(Header("request", "n", "x", "b"), wire_request_arrays(arrays)))
    return msg, request_arrays(msg, needs=())


@pytest.mark.parametrize("ids, mats, narrow", [
    (np.arange(5, 1005, dtype=np.uint64) * 7, np.arange(1000, dtype=np.int32) % 5, True),
    # ids spanning more than 32 bits, a material id past 16 bits: sent as they are
    (np.array([0, 1 << 33, 2**64 - 1], dtype=np.uint64), np.array([0, 70000, 3], dtype=np.int32), False),
])
def test_integer_fields_are_narrowed_only_where_lossless(ids, mats, narrow):
    n = len(ids)
    msg, back = _wire_roundtrip({"sample_id": ids, "material": mats, "position": np.zeros((n, 3))})
    assert (SAMPLE_DELTA in msg.arrays) == narrow and (MATERIAL_U2 in msg.arrays) == narrow
    assert back["sample_id"].dtype == np.uint64 and back["material"].dtype == np.int32
    np.testing.assert_array_equal(back["sample_id"], ids)
    np.testing.assert_array_equal(back["material"], mats)
    if narrow:   # 8 + 4 bytes become 4 + 2 per request
        assert msg.arrays[SAMPLE_DELTA].nbytes + msg.arrays[MATERIAL_U2].nbytes == 6 * n


@pytest.mark.parametrize("forge, field", [
    (lambda a: a.pop(SAMPLE_BASE), SAMPLE_BASE),                                   # delta without base
    (lambda a: a.update(sample_id=np.zeros(len(a[SAMPLE_DELTA]), np.uint64)), "also carries sample_id"),
    (lambda a: a.update({SAMPLE_BASE: np.zeros(2, np.uint64)}), SAMPLE_BASE),       # base not one value
    (lambda a: a.update({MATERIAL_U2: np.zeros((2, 2), np.uint16)}), MATERIAL_U2),  # wrong rank
])
def test_forged_narrowed_fields_are_refused_naming_the_field(forge, field):
    arrays = wire_request_arrays({"sample_id": np.arange(4, dtype=np.uint64), "material": np.zeros(4, np.int32),
                                  "position": np.zeros((4, 3))})
    forge(arrays)
    msg = decode(encode(Header("request", "n", "x", "b"), arrays))
    with pytest.raises(CodecError, match=field):
        request_arrays(msg, needs=())


# (b) ----------------------------------------------------------------------------------------------

def _entry_bytes(r, stream) -> list[int]:
    return [len(f[b"b"]) for _, f in r.xrange(stream)]


def test_pathtrace_bytes_per_request_are_at_most_half_each_way(wire):
    r, keys, scene, ch = wire
    op = _op(scene, "pathtrace", {"max_diffuse_bounces": 1})
    stream = keys.replica("n", 0)
    ensure_group(r, stream, "g")
    t = StreamTarget(ch, stream, "n", reads=op.reads)
    small, big = _requests(scene, 64), _requests(scene, 4160, seed=1)
    futs = [t.submit(small), t.submit(big)]
    out = _entry_bytes(r, stream)
    host = OpHost(r, keys, "wire", "n", op, "w1", lambda: [stream]).start()
    try:
        got = [f.result(timeout=30) for f in futs]
        replies = _entry_bytes(r, ch.reply_stream)
    finally:
        host.stop()
    per_request = (out[1] - out[0]) / (len(big) - len(small))      # the header cancels out
    # The Cornell box has no BSDF-library material, so pathtrace does not read wo here (the test
    # below): 30 bytes a row (float32 point and normal, narrowed material and sample id).
    assert per_request <= OLD_REQUEST / 2, per_request
    assert len(replies) >= 1   # the listener trims what it read but the last reply
    reply = decode(r.xrange(ch.reply_stream)[-1][1][b"b"])
    assert reply.arrays["radiance"].dtype.str == "<f4"
    assert reply.arrays["radiance"].nbytes / len(reply.arrays["radiance"]) <= OLD_REPLY / 2
    # and the numbers are the embedded op's, bit for bit
    np.testing.assert_array_equal(got[1], op.compute(big))
    assert got[1].mean() > 0


def test_pathtrace_reads_wo_only_on_a_scene_with_bsdf_library_materials(tmp_path):
    """A request at a glossy surface is drawn seen from wo (docs/materials.md); a scene of diffuse,
    mirror and glass only never reads it, so neither side of the wire carries it."""
    m = manifest("wire", {"n": {"op": "pathtrace", "placement": "cluster"}}, "n")
    plain = load_scene(scene_file(tmp_path, 8))
    doc = scene_doc(width=8)
    doc["materials"]["white"] = {"type": "roughconductor", "alpha": 0.2}
    glossy = load_scene(write_scene(tmp_path, doc, "glossy.yaml"))
    assert "wo" not in node_reads(m, ["n"], plain) and "wo" in node_reads(m, ["n"], glossy)
    assert "wo" in node_reads(m, ["n"])           # scene unknown: the most it may read
    for scene in (plain, glossy):   # the op itself (the host's side) agrees with the caller's proxy
        assert build_network(m, scene).nodes["n"].reads == node_reads(m, ["n"], scene)


# (c) ----------------------------------------------------------------------------------------------

GI = {"direct": {"op": "direct", **C},
      "caustics": {"op": "photonmap", **C, "params": {"map": "caustic", "photons": 2000, "k": 10}},
      "global": {"op": "photonmap", **C, "params": {"map": "global", "exclude_direct": True, "photons": 3000,
                                                    "k": 10}},
      "gather": {"op": "combine", "inputs": ["direct", "caustics", "global"]},
      "indirect": {"op": "irradiance_gradients", "inputs": ["gather"], **C,
                   "params": {"a": 0.5, "M": 4, "N": 12, "batch_rays": 4096}},
      "total": {"op": "combine", "inputs": ["direct", "caustics", "indirect"]}}


@pytest.mark.parametrize("case", ["pathtrace", "gi"])
def test_cluster_images_equal_embedded_bit_for_bit(case, pool, redis_server, tmp_path):
    if case == "pathtrace":
        m = manifest("wirept", {"pt": {"op": "pathtrace", **C, "params": {"max_diffuse_bounces": 2}}}, "pt")
    else:
        m = manifest("wiregi", GI, "total")
    sp = scene_file(tmp_path, 24)
    st = settings()
    ref = embedded(sp, m, st)
    res, _ = cluster(redis_server.url, sp, m, st)
    assert res.image.mean() > 0
    differ = int((res.image != ref).any(axis=2).sum())
    assert differ == 0, f"{differ} pixels differ"


def test_embedded_nodes_round_like_the_wire(tmp_path):
    """What makes (c) hold by construction: a node's requests enter rounded to float32 and its
    result leaves rounded to float32, in-process too."""
    scene = load_scene(scene_file(tmp_path, 16))
    op = _op(scene, "direct")
    b = _requests(scene, 256)
    out = op.compute(b)
    assert out.dtype == np.float64 and np.array_equal(out.astype(np.float32), out)
    rounded = RequestBundle.from_arrays(RequestBundle.wire_arrays(b.arrays()))
    np.testing.assert_array_equal(op.compute(rounded), out)
    # what an op's compute is given: only its fields, float32 values in float64 arrays
    seen = []

    class Echo(LightOp):
        READS = ("position", "material")

        def compute(self, requests):
            seen.append(requests)
            return requests.position * (1 + 1e-9)       # a result finer than float32

    echo = Echo(scene, {}, [], NodeContext("echo"))
    res = echo.compute(b)
    got = seen[0]
    assert got.normal is None and got.wo is None and got.sample_id is None
    assert got.position.dtype == np.float64 and not np.array_equal(got.position, b.position)
    np.testing.assert_array_equal(got.position, b.position.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(res, (got.position * (1 + 1e-9)).astype(np.float32))


# (d) ----------------------------------------------------------------------------------------------

def test_a_bundle_without_a_field_its_op_reads_is_refused_naming_it(wire):
    r, keys, scene, ch = wire
    op = _op(scene, "direct")
    b = _requests(scene, 16)
    lacking = RequestBundle(b.position, b.normal, b.wo, b.material, None)
    with pytest.raises(CodecError, match=r"a\.sample_id: missing.*reads position, normal, material, sample_id"):
        op.compute(lacking)                                        # embedded
    stream = keys.replica("n", 0)
    ensure_group(r, stream, "g")
    host = OpHost(r, keys, "wire", "n", op, "w1", lambda: [stream]).start()
    try:
        fut = ch.send(stream, "n", lacking.arrays(), len(lacking))   # a caller that sends too little
        with pytest.raises(ClusterError, match=r"bad request bundle: a\.sample_id: missing"):
            fut.result(timeout=30)
        (_, dead), = r.xrange(keys.dead)
        assert b"sample_id" in dead[b"reason"] and dead[b"delivered"] == b"1"   # at once, not retried
        # a field the op does not read may be left out: wo
        fine = RequestBundle(b.position, b.normal, None, b.material, b.sample_id)
        np.testing.assert_array_equal(ch.send(stream, "n", fine.arrays(), len(fine)).result(timeout=30),
                                      op.compute(b))
    finally:
        host.stop()
