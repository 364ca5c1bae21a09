"""irradiance_gradients: record estimates and gradients, interpolation, cache filling, determinism,
and the Cornell box against the reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from helpers.scene_docs import CAUSTICS, scene_doc, scene_file
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import LightOp, NodeContext
from lightnet.lighting.irradiance.gradients import RECORD_BIT, IrradianceGradients, select_sites
from lightnet.lighting.irradiance.records import RecordIndex, Records
from lightnet.lighting.registry import get_op
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene.description import parse_scene
from lightnet.scene.scene import Scene

REPO = Path(__file__).resolve().parents[1]
FULL = REPO.parent / "shared" / "reference" / "cornell-box" / "full.exr"


# --- helpers --------------------------------------------------------------------------------------

def make_scene(doc: dict) -> Scene:
    return Scene(parse_scene(doc, REPO))


def camera(width=8, height=8):
    return {"fov": 60, "width": width, "height": height,
            "look_at": {"origin": [0, -3, 1], "target": [0, 0, 0.5], "up": [0, 0, 1]}}


def wall_scene() -> Scene:
    """A floor (z = 0, normal +z) and a wall (y = 1, facing -y) under a point light: the light
    reflected by the wall varies smoothly, so irradiance on the floor has real gradients."""
    return make_scene({
        "camera": camera(),
        "materials": {"white": {"type": "diffuse", "reflectance": [0.8, 0.6, 0.4]}},
        "shapes": [
            {"name": "floor", "type": "rectangle", "material": "white",
             "to_world": [[5, 0, 0, 0], [0, 5, 0, 0], [0, 0, 5, 0], [0, 0, 0, 1]]},
            {"name": "wall", "type": "rectangle", "material": "white",
             "to_world": [[5, 0, 0, 0], [0, 0, -5, 1], [0, 5, 0, 0], [0, 0, 0, 1]]},
        ],
        "emitters": [{"type": "point", "position": [0.3, -0.5, 1.5], "intensity": [5, 4, 3]}],
    })


def closed_box_scene(width=8) -> Scene:
    """Inside a two-sided white cube: every hemisphere ray hits a diffuse surface."""
    return make_scene({
        "camera": {"fov": 70, "width": width, "height": width,
                   "look_at": {"origin": [0, -0.9, 0], "target": [0, 0, 0], "up": [0, 0, 1]}},
        "materials": {"white": {"type": "diffuse", "reflectance": [0.5, 0.7, 0.9], "twosided": True}},
        "shapes": [{"name": "box", "type": "cube", "material": "white",
                    "to_world": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}],
        "emitters": [{"type": "point", "position": [0, 0, 0], "intensity": [1, 1, 1]}],
    })


class ConstantRadiance(LightOp):
    """Test input: the same radiance from every surface, and a count of the bundles asked."""

    INPUTS = (0, 0)

    def __init__(self, L=(0.3, 0.5, 0.7)):
        self.L = np.asarray(L, dtype=np.float64)
        self.name = "const"
        self.calls = []

    def compute(self, requests):
        self.calls.append(len(requests))
        return np.broadcast_to(self.L, (len(requests), 3)).copy()


def make_op(scene, inp, **params) -> IrradianceGradients:
    return IrradianceGradients(scene, params, [inp], NodeContext("ig", seed=3))


def direct_op(scene):
    return get_op("direct")(scene, {"samples": 1}, [], NodeContext("direct", seed=3))


def records_at(op, p, n, base=0):
    p = np.atleast_2d(np.asarray(p, dtype=np.float64))
    n = np.atleast_2d(np.asarray(n, dtype=np.float64))
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    # Same ray ids for every record: the same jitter, so differences between records measure the
    # estimator's derivative, not its noise.
    ids = np.full(len(p), RECORD_BIT | np.uint64(base), dtype=np.uint64)
    return op.make_records(p, n, ids)


# --- record estimates and gradients ---------------------------------------------------------------

def test_translational_gradient_matches_finite_differences():
    sc = wall_scene()
    op = make_op(sc, direct_op(sc), M=48, N=150, setup_threads=1)
    P = np.array([0.1, 0.4, 0.0])
    up = [0, 0, 1]
    h = 0.04
    pts = [P, P + [h, 0, 0], P - [h, 0, 0], P + [0, h, 0], P - [0, h, 0]]
    r = records_at(op, pts, [up] * 5)
    fd_x = (r.E[1] - r.E[2]) / (2 * h)
    fd_y = (r.E[3] - r.E[4]) / (2 * h)
    g = r.grad_t[0]  # (channel, xyz)
    # The wall is toward +y: irradiance must grow toward it, a real, non-negligible gradient.
    assert (fd_y > 0.1 * r.E[0]).all()
    scale = np.abs(fd_y).max()
    np.testing.assert_allclose(g[:, 1], fd_y, rtol=0.15, atol=0.03 * scale)
    np.testing.assert_allclose(g[:, 0], fd_x, rtol=0.15, atol=0.05 * scale)
    assert np.abs(g[:, 2]).max() < 1e-9  # no component along the normal


def test_rotational_gradient_matches_finite_differences():
    sc = wall_scene()
    op = make_op(sc, direct_op(sc), M=48, N=150, setup_threads=1)
    P = [0.1, 0.4, 0.3]  # above the floor, so tilting the hemisphere does not dip below it
    d = 0.04
    ns = [[0, 0, 1], [0, -np.sin(d), np.cos(d)], [0, np.sin(d), np.cos(d)],
          [np.sin(d), 0, np.cos(d)], [-np.sin(d), 0, np.cos(d)]]
    r = records_at(op, [P] * 5, ns)
    g = r.grad_r[0]
    # E(N) ~ E_i + (N_i x N) . grad_r: check that prediction for each tilted normal.
    N0 = r.normal[0]
    pred = r.E[0][None, :] + np.einsum("cx,kx->kc", g, np.cross(N0, r.normal[1:]))
    diff_true = r.E[1:] - r.E[0]
    # Tilting toward the wall (+y) gains light: the sign and size of the change must match.
    assert (r.E[2] > r.E[1]).all()
    scale = np.abs(diff_true).max()
    np.testing.assert_allclose(pred - r.E[0], diff_true, atol=0.12 * scale)


def test_constant_radiance_gives_pi_L_and_zero_translation_gradient():
    sc = closed_box_scene()
    inp = ConstantRadiance()
    op = make_op(sc, inp, M=6, N=18, setup_threads=1)
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.8, 0.8, (20, 3))
    n = rng.normal(size=(20, 3))
    r = records_at(op, p, n)
    # rtol: the input's radiance leaves its node as float32 (the compact wire, lighting/facade.py)
    np.testing.assert_allclose(r.E, np.pi * inp.L[None, :] * np.ones((20, 1)), rtol=1e-7)
    assert np.abs(r.grad_t).max() < 1e-9
    # Harmonic mean distance inside a 2-unit cube: between the nearest wall and the diagonal.
    assert (r.R > 0.0).all() and (r.R < 2 * np.sqrt(3)).all()


def test_misses_and_backfaces_add_nothing():
    # Open scene: a one-sided panel above a point; seen from behind it must contribute nothing,
    # and rays into the void nothing either.
    doc = {
        "camera": camera(),
        "materials": {"m": {"type": "diffuse", "reflectance": 0.5}},
        "shapes": [{"name": "panel", "type": "rectangle", "material": "m",
                    "to_world": [[3, 0, 0, 0], [0, 3, 0, 0], [0, 0, 3, 1], [0, 0, 0, 1]]}],
        "emitters": [{"type": "point", "position": [0, 0, 3], "intensity": [1, 1, 1]}],
    }
    sc = make_scene(doc)
    inp = ConstantRadiance()
    op = make_op(sc, inp, M=4, N=12, setup_threads=1)
    r_back = records_at(op, [0, 0, 0], [0, 0, 1])   # panel's normal is +z: we see its back
    r_void = records_at(op, [0, 0, 0], [0, 0, -1])  # looking down into nothing
    assert np.abs(r_back.E).max() == 0 and np.abs(r_void.E).max() == 0
    doc["shapes"][0]["to_world"][2][2] = -3  # flip the panel to face down, toward the point
    sc2 = make_scene(doc)
    r_front = records_at(make_op(sc2, inp, M=4, N=12, setup_threads=1), [0, 0, 0], [0, 0, 1])
    assert (r_front.E > 0.5 * np.pi * inp.L).all()  # most of the hemisphere sees the panel


def test_mirror_chain_reaches_diffuse_and_skips_emission():
    # Below a mirror ceiling, a diffuse floor; the hemisphere of a point on the floor sees only the
    # mirror, so its light is the floor's radiance through the mirror (times the mirror albedo).
    doc = {
        "camera": camera(),
        "materials": {"floor": {"type": "diffuse", "reflectance": 0.5},
                      "mir": {"type": "mirror", "reflectance": [0.5, 0.5, 0.5]}},
        "shapes": [
            {"name": "floor", "type": "rectangle", "material": "floor",
             "to_world": [[50, 0, 0, 0], [0, 50, 0, 0], [0, 0, 50, 0], [0, 0, 0, 1]]},
            {"name": "mirror", "type": "rectangle", "material": "mir",
             "to_world": [[50, 0, 0, 0], [0, 50, 0, 0], [0, 0, -50, 1], [0, 0, 0, 1]]},
            {"name": "lamp", "type": "rectangle", "material": "floor", "emitter": {"type": "area", "radiance": 100},
             "to_world": [[0.1, 0, 0, 5], [0, 0.1, 0, 5], [0, 0, 0.1, 0.5], [0, 0, 0, 1]]},
        ],
    }
    sc = make_scene(doc)
    inp = ConstantRadiance()
    r = records_at(make_op(sc, inp, M=4, N=12, setup_threads=1), [0, 0, 0], [0, 0, 1])
    # Nearly all rays: mirror (0.5) then the floor (L); the lamp's emission is never added.
    np.testing.assert_allclose(r.E[0], 0.5 * np.pi * inp.L, rtol=0.02)


def test_input_is_asked_in_big_bundles():
    sc = closed_box_scene()
    inp = ConstantRadiance()
    op = make_op(sc, inp, M=4, N=12, batch_rays=4096, setup_threads=1)
    records_at(op, np.zeros((200, 3)), np.tile([0, 0, 1.0], (200, 1)))
    # 200 records x 48 rays = 9600 rays, 4096 per bundle: three calls, never one per ray.
    assert len(inp.calls) == 3 and sum(inp.calls) == 9600


# --- interpolation --------------------------------------------------------------------------------

def _hand_records(rng, k=12):
    p = rng.uniform(-0.2, 0.2, (k, 3))
    p[:, 2] = rng.uniform(-0.01, 0.01, k)
    n = np.tile([0, 0, 1.0], (k, 1)) + rng.normal(scale=0.15, size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    tang = lambda g: g - np.einsum("cx,x->c", g, nn)[:, None] * nn[None, :]  # noqa: E731
    gr, gt = [], []
    for nn in n:  # test-side construction, record by record
        gr.append(tang(rng.normal(size=(3, 3))))
        gt.append(tang(rng.normal(size=(3, 3))))
    return Records(p, n, rng.uniform(1, 2, (k, 3)), rng.uniform(0.5, 1.5, k), np.array(gr), np.array(gt))


def test_interpolation_follows_ward_formula():
    rng = np.random.default_rng(7)
    recs = _hand_records(rng)
    a = 0.4
    idx = RecordIndex(a)
    idx.insert(Records.concat([recs.__class__(*(getattr(recs, f)[:5] for f in Records.FIELDS))]))
    idx.insert(Records(*(getattr(recs, f)[5:] for f in Records.FIELDS)))  # two batches
    q = rng.uniform(-0.6, 0.6, (300, 3))
    q[:, 2] = 0
    qn = np.tile([0, 0, 1.0], (300, 1))
    E, cov = idx.interpolate(q, qn)
    n_counted = 0
    for i in range(len(q)):  # the reference: the formula, written out per point
        num, den = np.zeros(3), 0.0
        for j in range(len(recs)):
            dp = q[i] - recs.position[j]
            w = 1 / (np.linalg.norm(dp) / recs.R[j] + np.sqrt(1 - qn[i] @ recs.normal[j]))
            behind = dp @ (qn[i] + recs.normal[j]) / 2 < -0.05 * a * recs.R[j]
            if w > 1 / a and not behind:
                e = recs.E[j] + recs.grad_r[j] @ np.cross(recs.normal[j], qn[i]) + recs.grad_t[j] @ dp
                num += w * e
                den += w
                n_counted += 1
        assert cov[i] == (den > 0)
        if den > 0:
            np.testing.assert_allclose(E[i], np.maximum(num / den, 0), rtol=1e-10)
    assert n_counted > 50 and (~cov).any()  # the case mixes covered and uncovered points


def test_record_behind_point_does_not_count():
    idx = RecordIndex(0.3)
    rec = Records(np.array([[0, 0, 0.02]]), np.array([[0, 0, 1.0]]), np.ones((1, 3)), np.array([1.0]),
                  np.zeros((1, 3, 3)), np.zeros((1, 3, 3)))
    idx.insert(rec)
    _, cov = idx.interpolate(np.array([[0, 0, 0.0], [0, 0, 0.04]]), np.array([[0, 0, 1.0], [0, 0, 1.0]]))
    assert cov.tolist() == [False, True]  # below the record's surface: hidden; above: counts


def test_select_sites_spacing():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 1, (4000, 3))
    n = np.tile([0, 0, 1.0], (4000, 1))
    s = select_sites(p, n, 0.1, 0.2)
    assert len(s) > 20
    d = np.linalg.norm(p[s][:, None] - p[s][None], axis=2) + np.eye(len(s)) * 9
    assert d.min() >= 0.1
    assert (np.diff(s) > 0).all() and s[0] == 0  # first point is always chosen, order kept


# --- cache filling, fallbacks and determinism -----------------------------------------------------

def ig_network(scene, **params):
    doc = {"network": "t", "output": "sum", "nodes": {
        "direct": {"op": "direct"},
        "indirect": {"op": "irradiance_gradients", "inputs": ["direct"], "params": params},
        "sum": {"op": "combine", "inputs": ["direct", "indirect"]}}}
    net = build_network(parse_manifest(doc), scene, seed=5)
    net.setup()
    return net


def test_setup_covers_every_prepass_point_and_is_repeatable():
    sc = make_scene(scene_doc(width=24))
    net = ig_network(sc, M=4, N=12)
    op = net.nodes["indirect"]
    p, n = op.prepass_points()
    assert op.cache.covered(p, n).all()
    assert 10 < len(op.cache) < len(p)
    net2 = ig_network(sc, M=4, N=12)
    for f in Records.FIELDS:
        assert np.array_equal(getattr(op.cache.records, f), getattr(net2.nodes["indirect"].cache.records, f))


def test_compute_is_a_pure_function_of_each_request():
    sc = make_scene(scene_doc(width=24))
    op = ig_network(sc, M=4, N=12).nodes["indirect"]
    rng = np.random.default_rng(0)
    # Requests on the floor, many far outside what the camera saw (so fallbacks run too).
    k = 400
    pos = np.c_[rng.uniform(-0.99, 0.99, k), np.full(k, -1.0 + 1e-6), rng.uniform(-0.99, 0.99, k)]
    nrm = np.tile([0, 1.0, 0], (k, 1))
    b = RequestBundle(pos, nrm, nrm.copy(), np.zeros(k, np.int32), np.arange(k, dtype=np.uint64) + 1000)
    whole = op.compute(b)
    perm = rng.permutation(k)
    parts = np.concatenate([op.compute(b.subset(perm[:150])), op.compute(b.subset(perm[150:]))])
    out = np.empty_like(whole)
    out[perm] = parts
    assert np.array_equal(whole, out)
    assert whole.min() >= 0 and whole.max() > 0
    # Under the boxes the camera saw nothing: those requests must have taken the fallbacks.
    assert op.stats.get("fallback_records", 0) > 0 and op.stats.get("relaxed_lookups", 0) > 0


def test_camera_seeing_nothing_leaves_an_empty_cache_and_fallbacks_work():
    sc = wall_scene()
    sc.camera.to_world = np.diag([1.0, 1.0, -1.0, 1.0])  # looks down -z from below everything: sees nothing
    sc.camera.to_world[:3, 3] = [0, 0, -10]
    sc.camera.origin = sc.camera.to_world[:3, 3].copy()
    op = make_op(sc, direct_op(sc), M=4, N=12, setup_threads=1)
    op.setup()
    assert len(op.cache) == 0
    b = RequestBundle(np.array([[0.1, 0.4, 0.0]]), np.array([[0, 0, 1.0]]), np.array([[0, 0, 1.0]]),
                      np.zeros(1, np.int32), np.array([7], dtype=np.uint64))
    out = op.compute(b)
    assert (out > 0).all() and np.array_equal(out, op.compute(b))


def _box_seen_from_outside() -> Scene:
    """closed_box_scene with the camera outside the cube looking away: setup caches nothing."""
    sc = closed_box_scene()
    sc.camera.to_world = np.diag([1.0, 1.0, 1.0, 1.0])
    sc.camera.to_world[:3, 3] = [0, 0, 5]         # looks along +z from above the cube: no hit
    sc.camera.origin = sc.camera.to_world[:3, 3].copy()
    return sc


def _up_requests(points) -> RequestBundle:
    p = np.asarray(points, dtype=np.float64)
    up = np.tile([0, 0, 1.0], (len(p), 1))
    return RequestBundle(p, up, up.copy(), np.zeros(len(p), np.int32), np.arange(len(p), dtype=np.uint64) + 77)


def test_private_fallback_record_is_the_exact_estimate_at_the_request():
    """With nothing cached, every request gets a private record at itself. Inside a closed box
    whose every surface returns radiance L, a record's irradiance is exactly pi L (cosine-weighted
    strata: each of the M x N rays carries pi / (M N) of it), so the outgoing radiance is exactly
    albedo * L, whatever the position or normal."""
    sc = _box_seen_from_outside()
    inp = ConstantRadiance()
    op = make_op(sc, inp, M=4, N=12, setup_threads=1)
    op.setup()
    assert len(op.cache) == 0
    rng = np.random.default_rng(4)
    k = 40
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    b = RequestBundle(rng.uniform(-0.8, 0.8, (k, 3)), n, n.copy(), np.zeros(k, np.int32),
                      np.arange(k, dtype=np.uint64) + 5)
    albedo = sc.materials.albedo[0]
    np.testing.assert_allclose(op.compute(b), np.tile(albedo * inp.L, (k, 1)), rtol=1e-7)   # float32 out
    assert op.stats["fallback_records"] == k and op.stats["relaxed_lookups"] == 0


def test_relaxed_lookup_is_wards_interpolation_at_twice_the_threshold():
    """Hand-placed records (normals +z, no gradients, R = 0.5, a = 0.2, so a R = 0.1) and requests
    on their plane at chosen distances d: Ward's weight is R / d, a record counts at threshold t
    when d < t R. The expected values are computed here from that formula:
      * d = 0.5 a R from one record: covered by the frozen cache, its E;
      * d = 1.5 a R from one record: only the relaxed lookup (2a) covers it, again exactly its E;
      * d = 1.2 and 1.3 a R from two records: relaxed, their weighted mean (w = R / d);
      * d = 2.5 a R from the nearest record: not even relaxed, a private record (pi L, as above)."""
    sc = _box_seen_from_outside()
    inp = ConstantRadiance()
    a, R = 0.2, 0.5
    op = make_op(sc, inp, a=a, M=4, N=12, setup_threads=1)
    op.setup()
    pos = np.array([[-0.5, 0, 0], [0, 0.5, 0], [0.25, 0.5, 0], [0, -0.25, 0]])
    E = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 9.0, 2.0], [8.0, 8.0, 8.0]])
    k = len(pos)
    op.cache.insert(Records(pos, np.tile([0, 0, 1.0], (k, 1)), E, np.full(k, R), np.zeros((k, 3, 3)),
                            np.zeros((k, 3, 3))))
    aR = a * R
    q = [pos[0] + [0.5 * aR, 0, 0], pos[0] + [1.5 * aR, 0, 0], [1.2 * aR, 0.5, 0], pos[3] + [0, -2.5 * aR, 0]]
    w1, w2 = R / (1.2 * aR), R / (1.3 * aR)     # q[2] lies 1.2 a R from record 1, 1.3 a R from record 2
    albedo = sc.materials.albedo[0]
    expected = albedo / np.pi * np.array([E[0], E[0], (w1 * E[1] + w2 * E[2]) / (w1 + w2), np.pi * inp.L])
    np.testing.assert_allclose(op.compute(_up_requests(q)), expected, rtol=2e-7)   # float32 in and out
    assert op.stats["relaxed_lookups"] == 2 and op.stats["fallback_records"] == 1


def test_image_identical_for_one_thread_or_several():
    sc = make_scene(scene_doc(width=32))
    net = ig_network(sc, M=4, N=12)
    img1 = Renderer(sc, net, RenderSettings(spp=2, threads=1, tile_size=8, seed=1)).render().image
    img3 = Renderer(sc, net, RenderSettings(spp=2, threads=3, tile_size=16, seed=1)).render().image
    assert np.array_equal(img1, img3)
    # And a network built and set up anew renders the same image.
    img_b = Renderer(sc, ig_network(sc, M=4, N=12), RenderSettings(spp=2, threads=2, tile_size=32, seed=1)).render().image
    assert np.array_equal(img1, img_b)


# --- networks and validation ----------------------------------------------------------------------

def test_gi_preset_loads():
    assert get_op("photonmap") is not None
    m = load_manifest("gi")
    ops = {s.op for s in m.nodes.values()}
    assert {"irradiance_gradients", "direct", "photonmap", "combine"} <= ops
    ig = [s for s in m.nodes.values() if s.op == "irradiance_gradients"][0]
    assert ig.inputs[0] == "gather"   # then direct, caustics for the final gather (issue 22)


def _read(path):
    from lightnet.io import read_exr
    return read_exr(path)[0]


def test_cornell_mean_matches_full_reference():
    ref = _read(FULL)
    sc = make_scene(scene_doc())
    # Multi-bounce light through the network: path-traced radiance at the hemisphere hits (the
    # photon-map input of gi.yaml is another engineer's op; this checks the cache itself).
    doc = {"network": "t", "output": "sum", "nodes": {
        "direct": {"op": "direct"},
        "pt": {"op": "pathtrace", "params": {"rr_depth": 2}},
        "indirect": {"op": "irradiance_gradients", "inputs": ["pt"], "params": {"M": 6, "N": 18, "a": 0.25}},
        "sum": {"op": "combine", "inputs": ["direct", "indirect"]}}}
    net = build_network(parse_manifest(doc), sc, seed=0)
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=2, threads=2)).render().image
    rel = img.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)) - 1
    assert np.abs(rel).max() < 0.02, rel


def test_gi_preset_mean_matches_full_reference():
    ref = _read(FULL)
    sc = make_scene(scene_doc())
    net = build_network(load_manifest("gi"), sc)
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=2, threads=2)).render().image
    rel = img.mean(axis=(0, 1)) / ref.mean(axis=(0, 1)) - 1
    assert np.abs(rel).max() < 0.02, rel
    # The cache must carry a real share of the light: without it the image is direct light only.
    ig = net.nodes["indirect"]
    assert len(ig.cache) > 100 and ig.stats["records"] == len(ig.cache)


def test_gi_counts_every_path_once_with_glass_and_mirror(tmp_path):
    """gi.yaml on the caustics scene (glass and mirror spheres) against the unbiased path tracer:
    direct + caustic map + cache over (direct + caustic + global exclude_direct) must neither miss
    nor double-count light; double-counted caustics or direct light would be off by far more."""
    from lightnet.scene import load_scene

    sc = load_scene(scene_file(tmp_path, 48, src=CAUSTICS))

    def render(network, spp):
        net = build_network(load_manifest(network), sc)
        net.setup()
        return Renderer(sc, net, RenderSettings(spp=spp)).render().image

    gi, pt = render("gi", 16), render("pathtrace", 256)
    # Issue 4's acceptance bound for the image mean (measured: +0.5 %), not a derived one: the
    # 4-sd bound of this comparison (tile means of the difference, as in test_photonmap's
    # block_sd_of_mean) is 3-5 % per channel, dominated by the path tracer's caustics. What it
    # guards against is gross: a second copy of the direct light (29 % of this image's mean) or
    # of the global map (10-28 %). The tight checks of the parts are in test_photonmap.py.
    assert abs(gi.mean() / pt.mean() - 1) < 0.02
