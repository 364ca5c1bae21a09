"""The bundle codec: exact round trips, and clear errors (never a crash or a hang) on bad input."""

from __future__ import annotations

import random

import msgpack
import numpy as np
import pytest

from lightnet.distribution.codec import Header, decode, encode, request_arrays
from lightnet.distribution.keys import SessionKeys
from lightnet.errors import CodecError
from lightnet.lighting.bundle import RequestBundle


def bundle(n=5, seed=0) -> RequestBundle:
    g = np.random.default_rng(seed)
    return RequestBundle(g.normal(size=(n, 3)), g.normal(size=(n, 3)), g.normal(size=(n, 3)),
                         g.integers(0, 3, n).astype(np.int32), g.integers(0, 2**63, n).astype(np.uint64))


def header(**kw) -> Header:
    d = dict(kind="request", network="net", node="direct", bundle_id="c:1", reply_to=SessionKeys("s").reply("c"),
             attempt=0, trace_id="t1")
    d.update(kw)
    return Header(**d)


def test_round_trip_is_bit_exact_and_keeps_the_header():
    b = bundle(100)
    raw = encode(header(), b.arrays(), {"fill": 3})
    msg = decode(raw)
    assert msg.header == header(created_at=msg.header.created_at)
    assert msg.meta == {"fill": 3}
    back = RequestBundle.from_arrays(request_arrays(msg))
    for f in RequestBundle.FIELDS:
        a, c = getattr(b, f), getattr(back, f)
        if a is None:   # uv: carried only on textured scenes (tests/distribution/test_textured_cluster.py)
            assert c is None and f in RequestBundle.OPTIONAL
            continue
        assert a.dtype == c.dtype and a.shape == c.shape and a.tobytes() == c.tobytes()


def test_big_endian_input_travels_little_endian():
    a = np.arange(6, dtype=">f8").reshape(2, 3)
    msg = decode(encode(header(kind="result"), {"radiance": a}))
    assert msg.arrays["radiance"].dtype.str == "<f8"
    assert np.array_equal(msg.arrays["radiance"], a)


def _doc(**over):
    raw = encode(header(), bundle(2).arrays())
    doc = msgpack.unpackb(raw, raw=False)
    for path, v in over.items():
        d = doc
        *parents, last = path.split(".")
        for p in parents:
            d = d[p]
        if v is KeyError:
            del d[last]
        else:
            d[last] = v
    return msgpack.packb(doc, use_bin_type=True)


@pytest.mark.parametrize("over, field", [
    ({"v": 99}, "v:"),
    ({"h.bundle_id": 5}, "h.bundle_id"),
    ({"h.node": KeyError}, "h.node: missing"),
    ({"h.kind": "shell"}, "h.kind"),
    ({"a.position.dtype": "|O"}, "a.position.dtype"),
    ({"a.position.dtype": "<c16"}, "a.position.dtype"),
    ({"a.position.shape": [1, 1, 1, 1, 6]}, "a.position.shape"),
    ({"a.position.shape": [-2, 3]}, "a.position.shape"),
    ({"a.position.shape": [3, 3]}, "a.position.data"),
    ({"a.position.data": "text"}, "a.position.data"),
    ({"a": [1, 2]}, "a:"),
    ({"m": 7}, "m:"),
])
def test_malformed_fields_are_named(over, field):
    with pytest.raises(CodecError, match=field.replace(".", r"\.")):
        decode(_doc(**over))


def test_request_layout_is_checked():
    b = bundle(3)
    arrays = b.arrays()
    arrays["material"] = arrays["material"].astype(np.int64)
    with pytest.raises(CodecError, match="a.material: expected dtype <i4"):
        request_arrays(decode(encode(header(), arrays)))
    arrays = b.arrays()
    arrays["normal"] = arrays["normal"][:2]
    with pytest.raises(CodecError, match="a.normal: 2 rows"):
        request_arrays(decode(encode(header(), arrays)))
    arrays = b.arrays()
    del arrays["wo"]
    with pytest.raises(CodecError, match="a.wo: missing"):
        request_arrays(decode(encode(header(), arrays)))


def test_size_limit_is_checked_before_unpacking():
    raw = encode(header(), bundle(1000).arrays())
    with pytest.raises(CodecError, match="exceeds the limit"):
        decode(raw, max_bytes=len(raw) - 1)
    # a tiny message that claims a huge binary must not allocate it
    bomb = b"\x81\xa1a\xc6\x7f\xff\xff\xff"
    with pytest.raises(CodecError):
        decode(bomb)


def test_garbage_never_crashes_or_hangs():
    good = encode(header(), bundle(4).arrays())
    rng = random.Random(1)
    for i in range(3000):   # a hang would stop the suite here; how long it takes is bench/ business
        if i % 3 == 0:
            raw = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
        else:
            raw = bytearray(good)
            for _ in range(rng.randrange(1, 8)):
                raw[rng.randrange(len(raw))] = rng.randrange(256)
            raw = bytes(raw[: rng.randrange(1, len(raw) + 1)])
        try:
            msg = decode(raw)
            request_arrays(msg)
        except CodecError as exc:
            assert str(exc)
    for bad in (None, "text", 12):
        with pytest.raises(CodecError, match="expected bytes"):
            decode(bad)


def test_shapes_whose_size_overflows_are_rejected():
    """A shape whose element count overflows 64 bits must not pass the length check as 0 bytes."""
    import msgpack

    from lightnet.distribution.codec import Header, decode, encode
    from lightnet.errors import CodecError

    raw = msgpack.unpackb(encode(Header("data", "n", "x", "b1"), {"v": np.zeros(3)}), raw=False)
    raw["a"]["v"] = {"dtype": "<f8", "shape": [2 ** 39, 2 ** 39], "data": b""}
    with pytest.raises(CodecError, match=r"a\.v\.data"):
        decode(msgpack.packb(raw, use_bin_type=True), 1 << 20)
