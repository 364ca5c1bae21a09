"""photonmap LightOp: emission, tracing, chunk determinism, energy, density estimate, and the
image validations of networks/caustics.yaml and networks/photon-gi.yaml (issue 3)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers.scene_docs import CAUSTICS, CORNELL, scene_file
from lightnet.errors import ValidationError
from lightnet.lighting.bundle import RequestBundle, wire_result
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.photons.kdtree_estimate import PhotonMap
from lightnet.lighting.photons.tracing import emit
from lightnet.lighting.photons.photonmap import PhotonMapOp
from lightnet.lighting.registry import get_op
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene
from lightnet.scene.description import load_scene_file
from lightnet.scene.scene import Scene

REPO = Path(__file__).resolve().parents[1]
FULL_REF = REPO.parent / "shared" / "reference" / "cornell-box" / "full.exr"

# Where the line from the light's centre (0, 0.99, 0) through the glass sphere's centre
# (0.35, -0.45, 0.35) meets the floor: the middle of the glass sphere's caustic.
CAUSTIC_CENTER = np.array([0.35, -1.0, 0.35]) + (1.0 - 0.45) / 1.44 * np.array([0.35, 0.0, 0.35])
CAUSTIC_RADIUS = 0.2


# Helpers -------------------------------------------------------------------------------------

def make_op(scene, seed: int = 0, name: str = "pm", **params) -> PhotonMapOp:
    return PhotonMapOp(scene, params, [], NodeContext(name=name, seed=seed))


def small_scene(path: Path, size: int) -> Scene:
    desc = load_scene_file(path)
    desc.camera.width = desc.camera.height = size
    return Scene(desc, source=str(path))


def _rect(center, normal, half: float) -> list[list[float]]:
    """A rectangle's to_world: the [-1,1]^2 square scaled by ``half``, facing ``normal``."""
    n = np.asarray(normal, dtype=float)
    u = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = half * u, half * v, n, center
    return m.tolist()


def closed_box(tmp_path: Path, albedo, radiance: float, intensity: float) -> Scene:
    """The cube [-1,1]^3 seen from inside: six one-sided diffuse walls facing in, all of ``albedo``;
    the ceiling (2 x 2) is also an area emitter (``radiance``), and a point light (``intensity``)
    hangs inside. The other walls overhang the edges a little so no photon slips out through a seam."""
    half = 1.001
    walls = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            c = np.zeros(3)
            c[axis] = sign
            ceiling = axis == 1 and sign > 0
            # The emitting ceiling must not overhang: photons born outside the box would be lost.
            s = {"name": f"wall{axis}{int(sign)}", "type": "rectangle", "material": "wall",
                 "to_world": _rect(c, -c, 1.0 if ceiling else half)}
            if ceiling and radiance > 0:
                s["emitter"] = {"type": "area", "radiance": [radiance] * 3}
            walls.append(s)
    doc = {"camera": {"fov": 60, "width": 8, "height": 8, "to_world": np.eye(4).tolist()},
           "materials": {"wall": {"type": "diffuse", "reflectance": list(albedo)}},
           "shapes": walls, "emitters": []}
    if intensity > 0:
        doc["emitters"].append({"type": "point", "position": [0.2, -0.1, 0.3], "intensity": [intensity] * 3})
    p = tmp_path / "box.yaml"
    p.write_text(yaml.safe_dump(doc))
    return load_scene(p)


def render(scene, manifest, spp: int, aovs: bool = False, seed: int = 0, keep: bool = False):
    """Render with a freshly built network; ``keep`` returns the network open for more requests."""
    net = build_network(manifest, scene, memo=aovs, seed=seed)
    net.setup()
    res = Renderer(scene, net, RenderSettings(spp=spp, seed=seed, threads=2, aovs=aovs)).render()
    if not keep:
        net.close()
    return res, net


def caustic_mask(scene) -> np.ndarray:
    """Pixels whose centre sees the floor within CAUSTIC_RADIUS of the caustic's middle."""
    cam = scene.camera
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    o, d = cam.generate_rays(xs.ravel() + 0.5, ys.ravel() + 0.5)
    h = scene.tracer.intersect(o, d)
    floor = scene.shape_names.index("floor")
    near = np.linalg.norm(h.position - CAUSTIC_CENTER, axis=1) < CAUSTIC_RADIUS
    return (h.hit & (h.shape == floor) & near).reshape(cam.height, cam.width)


def floor_bundle(points: np.ndarray) -> RequestBundle:
    n = len(points)
    return RequestBundle(points, np.tile([0.0, 1.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)),
                         np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))


def geometric_sum_moments(rho: float, q: float, terms: int = 2000) -> tuple[float, float]:
    """E[S] and E[S^2] for S = sum_{i=0..K} (rho/q)^i, with P(K >= i) = q^i (Russian roulette)."""
    w = rho / q
    i = np.arange(terms)
    mean = float(np.sum(w ** i * q ** i))
    ii, jj = np.meshgrid(i[:400], i[:400])
    second = float(np.sum(w ** (ii + jj) * q ** np.maximum(ii, jj)))
    return mean, second


# Params and wiring --------------------------------------------------------------------------

def test_params_validated():
    def probs(params):
        with pytest.raises(ValidationError) as e:
            parse_manifest({"output": "a", "nodes": {"a": {"op": "photonmap", "params": params}}})
        return e.value.problems
    assert probs({"map": "volume"}) == ["nodes.a.params.map: must be one of caustic, global, got 'volume'"]
    assert probs({"filter": "gauss"})[0].startswith("nodes.a.params.filter: must be one of box, cone")
    assert probs({"k": 0})[0].startswith("nodes.a.params.k: must be >= 1")
    assert probs({"max_radius": 0})[0].startswith("nodes.a.params.max_radius: must be > 0")
    assert probs({"exclude_direct": 1}) == ["nodes.a.params.exclude_direct: expected bool, got int 1"]
    m = parse_manifest({"output": "a", "nodes": {"a": {"op": "photonmap", "params": {"max_radius": 1}}}})
    assert m.nodes["a"].params["max_radius"] == 1.0 and m.nodes["a"].params["map"] == "global"
    for name in ("caustics", "photon-gi"):
        man = load_manifest(name)
        ops = {n.op for n in man.nodes.values()}
        assert {"direct", "photonmap", "combine"} <= ops


def test_exclude_direct_rejected_on_caustic_map():
    sc = small_scene(CORNELL, 8)
    with pytest.raises(ValueError, match="exclude_direct"):
        make_op(sc, map="caustic", exclude_direct=True)
    with pytest.raises(RuntimeError, match="before setup"):
        make_op(sc, map="caustic").compute(floor_bundle(np.zeros((1, 3))))


def test_lighting_layer_imports_no_service_modules():
    code = ("import sys, lightnet.lighting.photons.photonmap, lightnet.lighting.registry as r; r.op_names(); "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('redis', 'msgpack', 'fastapi', 'asyncio') "
            "or m.startswith(('lightnet.distribution', 'lightnet.services'))]; print(bad); sys.exit(bool(bad))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


# Emission --------------------------------------------------------------------------------------

def test_emission_split_by_power_and_cosine(tmp_path):
    # Area light flux pi*L*A = pi*1*4 ~ 12.6; point light flux 4*pi*I = 4*pi*2 ~ 25.1.
    sc = closed_box(tmp_path, (0.5, 0.5, 0.5), radiance=1.0, intensity=2.0)
    n = 40_000
    key = np.uint64(12345)
    o, d, power = emit(sc, key, np.arange(n, dtype=np.uint64), n)
    flux_area = np.pi * 1.0 * 4.0
    flux_point = 4 * np.pi * 2.0
    # White lights: every photon carries exactly total flux / n.
    np.testing.assert_allclose(power, (flux_area + flux_point) / n, rtol=1e-12)
    from_point = np.linalg.norm(o - [0.2, -0.1, 0.3], axis=1) < 1e-9
    p = flux_point / (flux_area + flux_point)
    sigma = np.sqrt(p * (1 - p) / n)
    assert abs(from_point.mean() - p) < 5 * sigma
    # Area photons leave the ceiling (y = 1) downward, cosine-weighted: E[cos] = 2/3, sd sqrt(1/18).
    area = ~from_point
    assert np.all(np.abs(o[area, 1] - 1.0) < 1e-3)
    cos = -d[area, 1]
    assert cos.min() > 0
    assert abs(cos.mean() - 2 / 3) < 5 * np.sqrt(1 / 18 / area.sum())
    # Point photons: uniform over the sphere, so the mean direction is ~0 (sd 1/sqrt(3n) per axis).
    assert np.all(np.abs(d[from_point].mean(axis=0)) < 5 / np.sqrt(3 * from_point.sum()))


# Energy -------------------------------------------------------------------------------------

@pytest.mark.parametrize("albedo", [(0.5, 0.5, 0.5), (0.8, 0.5, 0.2)])
def test_energy_closed_box(tmp_path, albedo):
    """Every photon stays in the box, so the global map's stored power sums to flux * sum_j rho^j
    = flux / (1 - rho) per channel, and to flux * rho / (1 - rho) without first hits."""
    sc = closed_box(tmp_path, albedo, radiance=1.0, intensity=0.5)
    flux = np.pi * 4.0 + 4 * np.pi * 0.5
    n = 30_000
    q = max(albedo)
    for exclude in (False, True):
        op = make_op(sc, map="global", photons=n, chunk_size=8192, exclude_direct=exclude, max_bounces=400)
        op.setup()
        total = op.map.power.astype(np.float64).sum(axis=0)
        for c, rho in enumerate(albedo):
            mean, second = geometric_sum_moments(rho, q)
            if exclude:
                # Dropping the first hit removes exactly 1 from S on every path.
                second, mean = second - 2 * mean + 1, mean - 1
            expected = flux * mean
            sigma = flux * np.sqrt((second - mean ** 2) / n)
            assert abs(total[c] - expected) < 5 * sigma, (exclude, c, total[c], expected, sigma)
            analytic = flux * (rho / (1 - rho) if exclude else 1 / (1 - rho))
            assert abs(expected - analytic) < 1e-9 * analytic
    caustic = make_op(sc, map="caustic", photons=5000)
    caustic.setup()
    assert len(caustic.map) == 0  # no mirrors or glass: no L S+ D paths


# Determinism of chunked shooting ---------------------------------------------------------------

def test_chunks_and_threads_give_the_identical_map():
    sc = small_scene(CAUSTICS, 8)
    kw = dict(map="global", photons=20_000, max_bounces=8)
    ref = make_op(sc, chunk_size=3000, setup_threads=1, **kw)
    assert ref.setup_tasks() == 7
    ref.setup()
    threaded = make_op(sc, chunk_size=3000, setup_threads=4, **kw)
    threaded.setup()
    # As a cluster would: tasks run out of order (elsewhere), results handed over in index order.
    manual = make_op(sc, chunk_size=3000, **kw)
    parts = {i: manual.run_setup_task(i) for i in reversed(range(manual.setup_tasks()))}
    manual.finish_setup([parts[i] for i in range(manual.setup_tasks())])
    one_chunk = make_op(sc, chunk_size=20_000, setup_threads=1, **kw)
    one_chunk.setup()
    assert len(ref.map) > 20_000  # diffuse inter-reflection stores several photons per path
    for other in (threaded, manual, one_chunk):
        for f in ("position", "direction", "power"):
            assert np.array_equal(getattr(ref.map, f), getattr(other.map, f)), f
    pts = np.column_stack([np.linspace(-0.9, 0.9, 50), np.full(50, -1.0), np.linspace(-0.9, 0.9, 50)])
    b = floor_bundle(pts)
    assert np.array_equal(ref.compute(b), manual.compute(b))
    other_seed = make_op(sc, seed=1, chunk_size=3000, **kw)
    other_seed.setup()
    assert not np.array_equal(other_seed.map.position[:100], ref.map.position[:100])


# Density estimate ---------------------------------------------------------------------------

def knn_mean(filt: str, k: int, cone_k: float = 1.1) -> float:
    """Exact mean of the k-nearest estimate over Poisson (or uniformly scattered) photons of flux
    density 1 on a plane, far from edges. pi r_k^2 times the photon density is Gamma(k, 1), so
    E[1 / (pi r^2 density)] = 1 / (k - 1); given r, the k - 1 inner photons are uniform in the
    disc, where every kernel averages 1 (that is their normalisation), and the k-th lies at d = r.
    So E[estimate] = (k - 1 + w(r)) / (k - 1): box w(r) = 1, cone (1 - 1/c) / (1 - 2/(3c)),
    Epanechnikov 0."""
    w_r = {"box": 1.0, "cone": (1 - 1 / cone_k) / (1 - 2 / (3 * cone_k)), "epanechnikov": 0.0}[filt]
    return (k - 1 + w_r) / (k - 1)


@pytest.mark.parametrize("filt", ["box", "cone", "epanechnikov"])
def test_density_estimate_of_uniform_photons(filt):
    """One million photons spread uniformly over the square [-1,1]^2 (y = 0), total power 4: flux
    density 1. At 1600 interior points the estimate's mean must equal the exact mean of the
    k-nearest estimator (knn_mean: its bias is computed, not allowed for) within 4 sd of the
    mean. The points lie 0.046 apart and the k-nearest discs are 0.032 wide, so the discs do not
    overlap, the estimates are independent and sd = sample sd / sqrt(1600) (about 0.18 %: the
    bound is about 0.7 %). A normalisation 2 % off fails by more than 10 sd."""
    rng = np.random.default_rng(7)
    m, k, side = 1_000_000, 200, 40
    xz = rng.uniform(-1, 1, (m, 2))
    pos = np.column_stack([xz[:, 0], np.zeros(m), xz[:, 1]])
    direction = np.tile([0.0, -1.0, 0.0], (m, 1))
    power = np.full((m, 3), 4.0 / m)
    pm = PhotonMap(pos, direction, power)
    g = np.linspace(-0.9, 0.9, side)
    qx, qz = np.meshgrid(g, g)
    q = np.column_stack([qx.ravel(), np.zeros(side * side), qz.ravel()])
    up = np.tile([0.0, 1.0, 0.0], (len(q), 1))
    est = pm.flux_density(q, up, k, max_radius=0.5, filter=filt)[:, 0]
    r_typical = np.sqrt(k / (np.pi * m / 4))
    assert 2 * r_typical < g[1] - g[0]            # the independence the bound relies on
    sd = est.std() / np.sqrt(len(est))
    assert sd < 0.003                              # the bound really is tight
    assert abs(est.mean() - knn_mean(filt, k)) < 4 * sd, (est.mean(), knn_mean(filt, k), sd)
    # Photons arriving from the other side of the surface are not counted.
    assert np.all(pm.flux_density(q, -up, k, 0.5, filt) == 0)


def test_density_estimate_sparse_uses_max_radius():
    # Fewer than k photons within max_radius: the box estimate is their power over pi R^2;
    # with k found, r is the k-th distance (0.02 here).
    pos = np.array([[0.01, 0.0, 0.0], [0.0, 0.0, -0.02], [0.05, 0.0, 0.05], [0.5, 0.0, 0.0]])
    pm = PhotonMap(pos, np.tile([0.0, -1.0, 0.0], (4, 1)), np.array([[1.0, 2.0, 3.0]] * 4))
    est = pm.flux_density(np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), k=4, max_radius=0.1, filter="box")
    np.testing.assert_allclose(est[0], 3 * np.array([1.0, 2.0, 3.0]) / (np.pi * 0.1 ** 2), rtol=1e-6)
    est = pm.flux_density(np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), k=2, max_radius=0.1, filter="box")
    np.testing.assert_allclose(est[0], 2 * np.array([1.0, 2.0, 3.0]) / (np.pi * 0.02 ** 2), rtol=1e-5)


# Image validations -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def caustic_images():
    sc = small_scene(CAUSTICS, 64)
    photon, net = render(sc, load_manifest("caustics"), spp=32, aovs=True, keep=True)
    reference, _ = render(sc, load_manifest(REPO / "examples" / "caustics" / "reference.yaml"), spp=256)
    return sc, photon, reference, net


def test_caustics_match_pathtrace_image_mean(caustic_images):
    """caustics.yaml against pathtrace with max_diffuse_bounces 1 (the same light paths): image mean
    within 2% per channel. (Noise of the two 64x64 renders here is a few tenths of a percent.)"""
    _, photon, reference, _ = caustic_images
    rel = photon.image.mean(axis=(0, 1)) / reference.image.mean(axis=(0, 1)) - 1
    assert np.all(np.abs(rel) < 0.02), rel


def test_caustic_region_matches_pathtrace(caustic_images):
    """Mean brightness over the glass sphere's caustic within 10% of pathtrace (max_diffuse_bounces
    1). Evaluated at 1200 floor points of the caustic disc (seen from the camera) rather than pixels,
    so that 256 path samples per point put the reference's noise near 1%, far below the bound."""
    sc, _, _, net = caustic_images
    rng = np.random.default_rng(3)
    r = CAUSTIC_RADIUS * np.sqrt(rng.uniform(size=1200))
    phi = rng.uniform(0, 2 * np.pi, 1200)
    pts = CAUSTIC_CENTER + np.column_stack([r * np.cos(phi), np.zeros(1200), r * np.sin(phi)])
    wo = sc.camera.origin - pts
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    n = len(pts)
    floor_mat = sc.shape_material[sc.shape_names.index("floor")]
    b = RequestBundle(pts, np.tile([0.0, 1.0, 0.0], (n, 1)), wo, np.full(n, floor_mat, np.int32),
                      np.arange(n, dtype=np.uint64))
    photon = net.nodes["total"].compute(b).mean(axis=0)
    caustic = net.nodes["caustic"].compute(b).mean(axis=0)
    spp = 256
    rep = RequestBundle(np.repeat(pts, spp, 0), np.repeat(b.normal, spp, 0), np.repeat(wo, spp, 0),
                        np.repeat(b.material, spp), np.arange(n * spp, dtype=np.uint64))
    cls = get_op("pathtrace")
    pt = cls(sc, {"max_diffuse_bounces": 1}, [], NodeContext(name="pathtrace", seed=0))
    ref = pt.compute(rep).mean(axis=0)
    # The region really is a caustic: most of its light comes through the glass sphere.
    assert np.all(caustic > 0.8 * photon)
    rel = photon / ref - 1
    assert np.all(np.abs(rel) < 0.10), rel


def test_caustic_aov_is_the_caustic_alone(caustic_images):
    sc, photon, _, _ = caustic_images
    aov = photon.aovs
    assert set(aov) == {"direct", "caustic", "total"}
    np.testing.assert_allclose(aov["total"], aov["direct"] + aov["caustic"], rtol=1e-9, atol=1e-12)
    mask = caustic_mask(sc)
    c = aov["caustic"].mean(axis=2)
    # Inside the glass sphere's shadow direct light is nearly gone and the caustic dominates.
    assert c[mask].mean() > 10 * c[~mask].mean()
    assert c[mask].mean() > aov["direct"].mean(axis=2)[mask].mean()


def block_sd_of_mean(diff: np.ndarray, block: int = 8) -> np.ndarray:
    """Standard deviation of the image mean of ``diff`` (H, W, 3), per channel, from the spread of
    its means over block x block tiles. A photon map's error is correlated over a density
    estimate's disc (a pixel or two here), not over 8 pixels, so tile means are close to
    independent and sd = (sd of the tile means) / sqrt(tiles). Whatever else varies from tile to
    tile (the reference's own noise, bias that changes over the image) only widens it."""
    h, w, _ = diff.shape
    tiles = diff.reshape(h // block, block, w // block, block, 3).mean(axis=(1, 3)).reshape(-1, 3)
    return tiles.std(axis=0, ddof=1) / np.sqrt(len(tiles))


def test_photon_gi_matches_full_reference():
    """photon-gi.yaml on the Cornell box against Mitsuba's references, part by part, each within 4 sd
    of its image mean (sd from block_sd_of_mean, computed here from the difference images):
      * the `direct` AOV against direct.exr - emitters.exr (one bounce; Mitsuba's max_depth 2 less 1);
      * the photon maps' AOVs (global + caustic) against full.exr - direct.exr (every later bounce).
    Their sum with the emitters seen directly is the image. Compared whole, the image mean hides a
    5 % error in either part (direct light is 22-24 % of the mean, and the light itself ~45 %); part
    by part the bounds are about 1 %, so a 0.95x `direct` or a photon map 2 % off fails. The k-nearest
    estimate's own bias on flat walls is 0.1 % (knn_mean(cone, 200)), well inside."""
    from lightnet.io import read_exr

    def ref64(name):  # with a box pixel filter, a 64x64 pixel is exactly the mean of a 4x4 block at 256
        return read_exr(FULL_REF.parent / name)[0].reshape(64, 4, 64, 4, 3).mean(axis=(1, 3))
    full, direct, emitters = ref64("full.exr"), ref64("direct.exr"), ref64("emitters.exr")
    res = render(small_scene(CORNELL, 64), load_manifest("photon-gi"), spp=16, aovs=True)[0]
    a = res.aovs
    parts = {"direct": (a["direct"], direct - emitters),
             "photon maps": (a["global"] + a["caustic"], full - direct)}
    for name, (ours, ref) in parts.items():
        err = ours.mean(axis=(0, 1)) - ref.mean(axis=(0, 1))
        bound = 4 * block_sd_of_mean(ours - ref)
        rel = bound / ref.mean(axis=(0, 1))
        assert np.all(rel < 0.015), (name, rel)        # tight enough to see a 2 % error
        assert np.all(np.abs(err) < bound), (name, err / ref.mean(axis=(0, 1)), rel)


def test_cli_aovs_write_the_caustic_layer(tmp_path):
    from lightnet.cli import main
    from lightnet.io import read_exr
    scene = scene_file(tmp_path, 24, src=CAUSTICS)
    out = tmp_path / "c.exr"
    assert main(["render", str(scene), "--network", "caustics", "--spp", "2", "--aovs", "-o", str(out),
                 "-q", "--threads", "1"]) == 0
    _, layers = read_exr(out)
    assert {"direct", "caustic", "total"} <= set(layers)
    assert layers["caustic"].max() > 0
    np.testing.assert_allclose(layers["total"], layers["direct"] + layers["caustic"], rtol=1e-5, atol=1e-6)


def test_global_map_alone_gives_full_illumination():
    """A global map of every diffuse hit, visualized directly with no `direct` node, carries all of
    L D (S|D)* D: its AOV must match full.exr - emitters.exr (everything but the light seen
    directly) within 4 sd of the image mean (block_sd_of_mean: 1.2 to 1.9 % here; measured error
    -0.1 to +0.2 %). Direct light is 22-24 % of this image's mean and indirect 13-33 %, so a map
    that lost either fails by far, and a density estimate 2 % off fails too."""
    from lightnet.io import read_exr

    def ref64(name):
        return read_exr(FULL_REF.parent / name)[0].reshape(64, 4, 64, 4, 3).mean(axis=(1, 3))
    ref = ref64("full.exr") - ref64("emitters.exr")
    man = parse_manifest({"output": "g", "nodes": {"g": {"op": "photonmap", "params": {
        "map": "global", "photons": 500_000, "k": 200, "max_radius": 0.2}}}})
    g = render(small_scene(CORNELL, 64), man, spp=4, aovs=True)[0].aovs["g"]
    err = g.mean(axis=(0, 1)) - ref.mean(axis=(0, 1))
    bound = 4 * block_sd_of_mean(g - ref)
    assert np.all(bound / ref.mean(axis=(0, 1)) < 0.02), bound / ref.mean(axis=(0, 1))
    assert np.all(np.abs(err) < bound), (err / ref.mean(axis=(0, 1)), bound / ref.mean(axis=(0, 1)))


# An empty caustic map without specular materials --------------------------------------------

def test_caustic_map_without_specular_materials_shoots_nothing():
    """The Cornell box has no mirror or glass: no photon can follow L S+ D, so the caustic map
    declares no setup tasks and is empty, exactly what tracing every photon gives."""
    from lightnet.lighting.photons.tracing import trace_photons
    sc = small_scene(CORNELL, 8)
    op = make_op(sc, map="caustic", photons=100_000)
    assert op.setup_tasks() == 0
    op.setup()
    assert len(op.map) == 0
    traced = trace_photons(sc, op.key, 0, 20_000, 100_000, "caustic")
    assert all(len(v) == 0 for v in traced.values())
    manual = make_op(sc, map="caustic", photons=100_000)
    manual.finish_setup([])  # what a cluster does with zero tasks
    b = floor_bundle(np.zeros((5, 3)))
    assert np.array_equal(op.compute(b), np.zeros((5, 3)))
    assert np.array_equal(manual.compute(b), np.zeros((5, 3)))
    # With glass and a mirror in the scene the map is shot as before.
    assert make_op(small_scene(CAUSTICS, 8), map="caustic", photons=100_000).setup_tasks() == 2


# Precomputed irradiance (Christensen 1999) ----------------------------------------------------

def test_precompute_params_validated():
    with pytest.raises(ValidationError) as e:
        parse_manifest({"output": "a", "nodes": {"a": {"op": "photonmap", "params": {"precompute_stride": 1}}}})
    assert e.value.problems[0].startswith("nodes.a.params.precompute_stride: must be >= 2")
    m = parse_manifest({"output": "a", "nodes": {"a": {"op": "photonmap", "params": {"precompute": True}}}})
    assert m.nodes["a"].params["precompute"] is True
    assert load_manifest("gi").nodes["global"].params["precompute"] is True


def test_precomputed_estimate_of_uniform_photons_is_unbiased():
    """Uniform photons of flux density 1 on [-1,1]^2 (as in the direct-estimate test above): the
    value read from the nearest precomputed site must average like the direct estimate at the
    query points. The 1600 points lie 0.046 apart, more than the k-nearest disc's diameter
    (2 x 0.014), so the paired differences are nearly independent: the bound is 5 sd of their
    mean, sd = sample sd / sqrt(1600) (0.39 %: bound 2 %; measured difference -0.1 %). Counting
    each site's own photon puts the mean +4.4 % high, leaving out only the site's own photon (not
    the other sites) -4.4 % low (measured): either fails."""
    from lightnet.lighting.photons.kdtree_estimate import PrecomputedIrradiance
    rng = np.random.default_rng(7)
    m, k = 200_000, 30
    xz = rng.uniform(-1, 1, (m, 2))
    pm = PhotonMap(np.column_stack([xz[:, 0], np.zeros(m), xz[:, 1]]), np.tile([0.0, -1.0, 0.0], (m, 1)),
                   np.full((m, 3), 4.0 / m))
    pre = PrecomputedIrradiance(pm, np.tile([0.0, 1.0, 0.0], (m, 1)), 4, k, 0.5, "cone", 1.1)
    assert len(pre) == m // 4
    g = np.linspace(-0.9, 0.9, 40)
    qx, qz = np.meshgrid(g, g)
    q = np.column_stack([qx.ravel(), np.zeros(1600), qz.ravel()])
    up = np.tile([0.0, 1.0, 0.0], (1600, 1))
    direct = pm.flux_density(q, up, k, 0.5)[:, 0]
    flux, found = pre.lookup(q, up)
    assert found.all()
    sd = (flux[:, 0] - direct).std() / np.sqrt(1600)
    assert abs(flux[:, 0].mean() - direct.mean()) < 5 * sd, (flux[:, 0].mean(), direct.mean(), sd)
    # And both near 1: k-nearest bias about 1 / (k - 1), noise 1 / sqrt(1600 k) = 0.46 %.
    assert abs(flux.mean() - 1.0) < 1 / (k - 1) + 5 / np.sqrt(1600 * k)
    # A request exactly at a site reads that site's value; one facing the other way finds none.
    np.testing.assert_array_equal(pre.lookup(pre.position[:500], pre.normal[:500].astype(float))[0], pre.flux[:500])
    assert not pre.lookup(q, -up)[1].any()


@pytest.fixture(scope="module")
def cornell_global_maps():
    sc = small_scene(CORNELL, 32)
    kw = dict(map="global", exclude_direct=True, photons=100_000, k=30, max_radius=0.2)
    full = make_op(sc, name="global", **kw)
    full.setup()
    pre = make_op(sc, name="global", precompute=True, precompute_stride=8, **kw)
    pre.setup()
    return sc, full, pre


def camera_hit_bundle(sc) -> RequestBundle:
    """Requests at the diffuse surfaces every pixel centre sees, normals on the camera's side."""
    cam = sc.camera
    ys, xs = np.mgrid[0:cam.height, 0:cam.width]
    o, d = cam.generate_rays(xs.ravel() + 0.5, ys.ravel() + 0.5)
    h = sc.tracer.intersect(o, d)
    i = np.nonzero(h.hit & (sc.materials.kind[np.maximum(h.material, 0)] == 0))[0]
    nrm = np.where((np.einsum("ij,ij->i", h.ng[i], d[i]) < 0)[:, None], h.ng[i], -h.ng[i])
    return RequestBundle(h.position[i], nrm, -d[i], h.material[i], np.arange(len(i), dtype=np.uint64))


def test_precomputed_matches_direct_estimate_on_cornell_box(cornell_global_maps):
    """gi.yaml's global map (100k photons, k = 30, every 8th photon a site) read at the 900 diffuse
    points a 32x32 camera sees: the mean per channel within 1 % + 4 sd of the direct estimate.
    The points lie 0.06..0.12 apart, the k-nearest discs are ~0.04 wide, so the paired differences
    are nearly independent and sd is their sample sd / sqrt(n) (0.8 to 1.0 % here). The 1 % allows
    for the nearest-site lookup itself: sites lie on the surfaces, so near an open edge or a crease
    the nearest one lies further in than the request, whose own disc loses more to the edge
    (measured +1.9 / +1.1 / +1.4 % in R, G, B). Counting each site's own photon adds about +7 %."""
    sc, full, pre = cornell_global_maps
    for f in ("position", "direction", "power"):
        assert np.array_equal(getattr(full.map, f), getattr(pre.map, f)), f   # same map either way
    b = camera_hit_bundle(sc)
    assert len(b) > 800
    a, c = full.compute(b), pre.compute(b)
    w = b.for_op(RequestBundle.FIELDS)   # what a node sees: the compact wire's float32 values
    _, found = pre.precomputed.lookup(w.position, w.normal)
    assert found.mean() > 0.95
    # Rows without an agreeing site get the sites' own estimator there (the map less the sites).
    alb = sc.materials.albedo[b.material[~found]] / np.pi
    np.testing.assert_array_equal(c[~found], wire_result(alb * pre.precomputed.rest.flux_density(
        w.position[~found], w.normal[~found], 30, 0.2)))
    assert pre.map._tree is None   # the whole map's kd-tree was never needed
    for ch in range(3):
        sd = (c[:, ch] - a[:, ch]).std() / np.sqrt(len(b))
        assert abs(c[:, ch].mean() - a[:, ch].mean()) < 0.01 * a[:, ch].mean() + 4 * sd, ch


def test_precomputed_identical_for_any_threads_or_task_order(cornell_global_maps):
    sc, _, ref = cornell_global_maps
    kw = dict(map="global", exclude_direct=True, photons=100_000, k=30, max_radius=0.2, precompute=True,
              precompute_stride=8)
    one = make_op(sc, name="global", setup_threads=1, **kw)
    one.setup()
    manual = make_op(sc, name="global", setup_threads=3, **kw)
    parts = {i: manual.run_setup_task(i) for i in reversed(range(manual.setup_tasks()))}
    assert {"position", "direction", "power", "normal"} == set(parts[0])
    manual.finish_setup([parts[i] for i in range(manual.setup_tasks())])
    assert manual.more_setup() and manual.setup_tasks() > 1   # the sites' values: a second round, in slices
    parts = {i: manual.run_setup_task(i) for i in reversed(range(manual.setup_tasks()))}
    manual.finish_setup([parts[i] for i in range(manual.setup_tasks())])
    assert not manual.more_setup()
    assert len(ref.precomputed) > 8192   # more than one slice of sites: the pool really splits work
    for other in (one, manual):
        assert np.array_equal(ref.precomputed.flux, other.precomputed.flux)
        assert np.array_equal(ref.precomputed.normal, other.precomputed.normal)
    b = camera_hit_bundle(sc)
    assert np.array_equal(ref.compute(b), one.compute(b))
    # Bundle split does not matter either.
    halves = np.concatenate([manual.compute(b.subset(slice(0, 300))), manual.compute(b.subset(slice(300, None)))])
    assert np.array_equal(ref.compute(b), halves)


@pytest.mark.parametrize("scene_path,kind,exclude", [(CAUSTICS, "global", False), (CAUSTICS, "caustic", False),
                                                     (CORNELL, "global", True)])
def test_tracing_kernel_matches_numpy_reference(scene_path, kind, exclude):
    """The jitted bounce step draws the same random numbers for the same decisions as the numpy
    version it replaced (kept as oracles.trace_photons_numpy): the same photons stored, the same arrays
    (bit for bit, as measured here; glass and mirrors exercised in the caustics scene)."""
    from lightnet.lighting.photons.tracing import trace_photons
    from helpers.oracles import trace_photons_numpy
    sc = small_scene(scene_path, 8)
    key = np.uint64(4242)
    a = trace_photons(sc, key, 1000, 6000, 20_000, kind, exclude, max_bounces=12, with_normal=True)
    b = trace_photons_numpy(sc, key, 1000, 6000, 20_000, kind, exclude, max_bounces=12, with_normal=True)
    assert set(a) == set(b) == {"position", "direction", "power", "normal"}
    assert len(a["position"]) > (200 if kind == "caustic" else 6000)
    for f in a:
        assert np.array_equal(a[f], b[f]), f
