"""Fuzzing the wire decoder: every input either decodes or raises CodecError, never anything else
(and a decoded request either passes the host's checks or is refused by them with a message)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from lightnet.distribution import integrity  # noqa: E402
from lightnet.distribution.codec import Header, decode, encode, request_arrays  # noqa: E402
from lightnet.distribution.keys import SessionKeys  # noqa: E402
from lightnet.errors import CodecError
from lightnet.lighting.bundle import RequestBundle  # noqa: E402

FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
LIMIT = 1 << 20


def _check(raw) -> None:
    try:
        msg = decode(raw, LIMIT)
    except CodecError:
        return
    try:
        arrays = request_arrays(msg)
    except CodecError:
        return
    problems = RequestBundle.from_arrays(arrays).problems({"materials": 3})
    assert all(isinstance(p, str) and ":" in p for p in problems)


def _valid(n: int = 4) -> bytes:
    h = Header("request", "net", "node", "b:1", reply_to=SessionKeys("s").reply("x"), trace_id="t")
    return encode(h, {"position": np.zeros((n, 3)), "normal": np.tile([0, 0, 1.0], (n, 1)),
                      "wo": np.tile([0, 0, 1.0], (n, 1)), "material": np.zeros(n, np.int32),
                      "sample_id": np.arange(n, dtype=np.uint64)})


scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**64, 2**64 - 1), st.floats(), st.text(max_size=20),
                    st.binary(max_size=64))
documents = st.recursive(scalars, lambda kids: st.one_of(st.lists(kids, max_size=6),
                                                          st.dictionaries(st.text(max_size=8), kids, max_size=6)),
                         max_leaves=40)
field_names = st.sampled_from(["v", "h", "a", "m", "kind", "network", "node", "bundle_id", "reply_to", "attempt",
                               "created_at", "trace_id", "dtype", "shape", "data", "position", "material"])


def _pack(doc):
    try:
        return msgpack.packb(doc, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return b"\xc1"


@FUZZ
@given(st.binary(max_size=2048))
def test_random_bytes(raw):
    _check(raw)


@FUZZ
@given(documents)
def test_random_msgpack_documents(doc):
    _check(_pack(doc))


@FUZZ
@given(st.dictionaries(field_names, documents, max_size=6), st.dictionaries(field_names, documents, max_size=8),
       st.dictionaries(field_names, st.fixed_dictionaries({"dtype": st.sampled_from(
           ["<f8", "<f4", "<i4", "<i8", "<u8", "|u1", "|b1", ">f8", "O", "<U4"]),
           "shape": st.lists(st.integers(-3, 2**41), max_size=4), "data": st.binary(max_size=256)}), max_size=5))
def test_documents_shaped_like_bundles(h, m, a):
    base = {"kind": "request", "network": "net", "node": "node", "bundle_id": "b", "reply_to": "r",
            "attempt": 0, "created_at": 0.0, "trace_id": ""}
    _check(_pack({"v": 1, "h": {**base, **h}, "a": a, "m": m}))


@FUZZ
@given(st.data())
def test_mutated_valid_bundles(data):
    raw = bytearray(_valid(data.draw(st.integers(0, 6))))
    for _ in range(data.draw(st.integers(1, 8))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert", "set"]))
        i = data.draw(st.integers(0, max(0, len(raw) - 1)))
        if op == "flip" and raw:
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "cut":
            del raw[i:i + data.draw(st.integers(1, 16))]
        elif op == "insert":
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=8))
        elif raw:
            raw[i] = data.draw(st.integers(0, 255))
    _check(bytes(raw))


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=512), st.booleans())
def test_with_a_cluster_key(raw, sign_it):
    key = b"fuzz-cluster-key-0123456789"
    mp = pytest.MonkeyPatch()
    mp.setenv(integrity.ENV_KEY, key.decode())
    try:
        _check(integrity.sign(raw, key) if sign_it else raw)
        _check(integrity.sign(_valid()[:len(raw)], key))
    finally:
        mp.undo()


def test_non_bytes_inputs():
    for x in (None, 1, "text", [b"x"], {"b": b""}):
        with pytest.raises(CodecError):
            decode(x)
