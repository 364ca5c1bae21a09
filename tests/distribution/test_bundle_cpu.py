"""Issue 19, cutting the per-bundle CPU: the hosted node's checks in one pass, and no second rounding
of a bundle that crossed the wire in its wire dtypes. Both must refuse and accept exactly what they
did before, with the same messages, and give a node the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from lightnet.distribution.codec import Header, encode
from lightnet.distribution.host import OpHost
from lightnet.distribution.keys import SessionKeys
from lightnet.distribution.worker import Delivery
from lightnet.lighting.bundle import RequestBundle

BOX = np.array([[-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]])
TABLES = {"materials": 4, "box": BOX}


def reference_problems(b: RequestBundle, tables: dict) -> list[str]:
    """The checks as numpy passes, as they were before the one-pass scan (HEAD 8038807)."""
    out = []
    for f, table in b.INDEX_FIELDS.items():
        a = getattr(b, f)
        size = tables.get(table)
        if size is None or a is None or not len(a):
            continue
        lo, hi = int(a.min()), int(a.max())
        if lo < 0 or hi >= size:
            out.append(f"{f}: values must be in [0, {size}) (the {table} table), got min {lo} max {hi}")
    finite = {}
    for f in b.FINITE_FIELDS:
        a = getattr(b, f)
        if a is None:
            continue
        finite[f] = bool(np.isfinite(a).all())
        if not finite[f]:
            bad = int(np.count_nonzero(~np.isfinite(a).all(axis=-1) if a.ndim > 1 else ~np.isfinite(a)))
            out.append(f"{f}: values must be finite, {bad} of {len(a)} rows are not")
    box = tables.get("box")
    for f in b.BOXED_FIELDS if box is not None else ():
        a = getattr(b, f)
        if a is None or not len(a) or not finite.get(f, bool(np.isfinite(a).all())):
            continue
        lo, hi = a.min(axis=0), a.max(axis=0)
        if (lo < box[0]).any() or (hi > box[1]).any():
            out.append(f"{f}: points must lie in the scene's box {np.round(box, 6).tolist()}, got "
                       f"{np.round([lo, hi], 6).tolist()}")
    for f in b.UNIT_FIELDS:
        a = getattr(b, f)
        if a is None or not len(a) or not finite.get(f, bool(np.isfinite(a).all())):
            continue
        sq = np.einsum("ij,ij->i", a, a)
        if np.abs(sq - 1.0).max() > 2 * b.UNIT_TOLERANCE:
            length = np.sqrt(sq)
            off = np.abs(length - 1.0) > b.UNIT_TOLERANCE
            if off.any():
                out.append(f"{f}: vectors must have unit length, got lengths from {length.min():.6g} "
                           f"to {length.max():.6g} ({int(np.count_nonzero(off))} rows off)")
    return out


def _unit(g, n):
    v = g.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _hostile(seed: int) -> RequestBundle:
    """A bundle with a few of every kind of damage, or none, in float64 or float32."""
    g = np.random.default_rng(seed)
    n = int(g.integers(0, 300))
    p = g.uniform(-0.9, 0.9, (n, 3)) * BOX[1]
    nrm, wo = _unit(g, n), _unit(g, n)
    mat = g.integers(0, 4, n).astype(np.int32)
    for a in (p, nrm, wo):
        if n and g.random() < 0.3:
            a[g.integers(0, n, 2), g.integers(0, 3, 2)] = g.choice([np.nan, np.inf, -np.inf])
    if n and g.random() < 0.3:
        p[g.integers(0, n), g.integers(0, 3)] = g.choice([-1, 1]) * 3.5
    for a in (nrm, wo):
        if n and g.random() < 0.4:   # lengths around the tolerance, on either side of it
            a[g.integers(0, n)] *= 1 + g.uniform(-2.5e-3, 2.5e-3)
    if n and g.random() < 0.2:
        mat[g.integers(0, n)] = g.choice([-1, 4, 99])
    b = RequestBundle(p, nrm, wo, mat, np.arange(n, dtype=np.uint64))
    if g.random() < 0.3:
        b = RequestBundle(*(a.astype(np.float32) if a.dtype == np.float64 else a for a in
                            (b.position, b.normal, b.wo)), b.material, b.sample_id)
    if g.random() < 0.3:   # a field not carried is not checked
        setattr(b, g.choice(["position", "normal", "wo", "material"]), None)
    return b


@pytest.mark.parametrize("seed", range(300))
def test_the_one_pass_checks_say_what_the_numpy_checks_said(seed):
    b = _hostile(seed)
    assert b.problems(TABLES) == reference_problems(b, TABLES)
    assert b.problems({}) == reference_problems(b, {})


# (scale of one row's length, refused): first order, | |v|^2 - 1 | <= 2e-3 passes; past it the
# length decides (| |v| - 1 | <= 1e-3). 1 + 0.9992e-3 lies within the scan's margin below the bound
# (the exact check decides), 1 + 0.99985e-3 past the bound but inside the tolerance.
LENGTHS = [(1 + 0.999e-3, False), (1 + 0.9992e-3, False), (1 + 0.99985e-3, False), (1 + 1.001e-3, True),
           (1 - 0.999e-3, False), (1 - 1.001e-3, True), (1 + 1.2e-3, True), (0.5, True)]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("scale,refused", LENGTHS)
def test_lengths_at_the_unit_tolerance_are_decided_as_before(scale, refused, dtype):
    n = 64
    v = np.tile([0.6, 0.0, 0.8], (n, 1)).astype(dtype)
    v[7] *= dtype(scale)
    b = RequestBundle(np.zeros((n, 3), dtype), v, v.copy(), np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))
    got = b.problems(TABLES)
    assert got == reference_problems(b, TABLES)
    assert bool(got) == refused
    assert all("unit length" in m and "(1 rows off)" in m for m in got)


def test_a_point_just_outside_the_box_is_refused_with_its_corners():
    n = 10
    p = np.zeros((n, 3))
    p[3, 2] = np.nextafter(3.0, 4.0)
    nrm = np.tile([0.0, 1.0, 0.0], (n, 1))
    b = RequestBundle(p, nrm, nrm.copy(), np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))
    got = b.problems(TABLES)
    assert len(got) == 1 and got[0].startswith("position: points must lie in the scene's box")
    assert got == reference_problems(b, TABLES)


@pytest.fixture
def host(redis_server):
    """An OpHost (never started) for node ``n`` whose op reads every field."""
    class Op:
        scene = None
        reads = frozenset(RequestBundle.FIELDS)
    keys = SessionKeys("bundlecpu")
    return OpHost(redis_server.client(), keys, "net", "n", Op(), "c", lambda: []), keys


def _delivery(keys, arrays) -> Delivery:
    h = Header("request", "net", "n", "b:1", reply_to=keys.reply("c"))
    return Delivery("s", b"1-0", {b"b": encode(h, arrays)})


def _bundle(n=50, seed=1) -> RequestBundle:
    g = np.random.default_rng(seed)
    nrm = _unit(g, n)
    return RequestBundle(g.uniform(-0.5, 0.5, (n, 3)) + 1e-9, nrm, _unit(g, n), np.zeros(n, np.int32),
                         np.arange(n, dtype=np.uint64) * 3, g.uniform(-2, 3, (n, 2)) + 1e-9,  # uv
                         _unit(g, n))   # shading_normal: every field of the layout is carried


def test_a_bundle_sent_in_the_wire_dtypes_is_not_rounded_again(host):
    h, keys = host
    b = _bundle()
    _, got = h._request(_delivery(keys, RequestBundle.wire_arrays(b.arrays())))
    inner = got.for_op(RequestBundle.FIELDS)
    assert inner is got                     # no second rounding, no copies
    want = b.for_op(RequestBundle.FIELDS)   # what the node computes on embedded
    assert set(b.present) == set(RequestBundle.FIELDS)   # a field added to the layout must be added here
    for f in RequestBundle.FIELDS:
        a = getattr(inner, f)
        assert a.dtype == RequestBundle.DTYPES[f] and a.tobytes() == getattr(want, f).tobytes()
        assert a.flags.writeable


def test_a_bundle_sent_in_float64_is_still_rounded_at_the_node(host):
    h, keys = host
    b = _bundle(seed=2)
    _, got = h._request(_delivery(keys, b.arrays()))   # compute dtypes: accepted, not yet rounded
    inner = got.for_op(RequestBundle.FIELDS)
    assert inner is not got
    want = b.for_op(RequestBundle.FIELDS)
    assert not np.array_equal(got.position, want.position)   # the values were not float32 ones
    for f in RequestBundle.FIELDS:
        assert getattr(inner, f).tobytes() == getattr(want, f).tobytes()
