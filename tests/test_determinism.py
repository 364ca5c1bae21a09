"""Counter-based randomness: images do not depend on threads, tile size (bundling) or order."""

from __future__ import annotations

import numpy as np

from helpers.scene_docs import scene_doc, scene_file, write_scene
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.sampling.rng import uniform, uniforms
from lightnet.sampling.stream_keys import stream_key
from lightnet.scene import load_scene


def render(scene, network, **kw):
    net = build_network(load_manifest(network), scene)
    net.setup()
    return Renderer(scene, net, RenderSettings(**kw)).render().image


def test_threads_and_tiles_do_not_change_the_image(tmp_path):
    sc = load_scene(scene_file(tmp_path, 48))
    for network in ("direct", "pathtrace"):
        a = render(sc, network, spp=4, threads=1, tile_size=32)
        b = render(sc, network, spp=4, threads=2, tile_size=8)
        c = render(sc, network, spp=4, threads=2, tile_size=48)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


def test_seed_changes_the_noise_not_the_mean(tmp_path):
    sc = load_scene(scene_file(tmp_path, 32))
    a = render(sc, "direct", spp=16, seed=1)
    b = render(sc, "direct", spp=16, seed=2)
    assert not np.array_equal(a, b)
    # Compare below the light: its few edge pixels are bright and dominate a small image's mean.
    assert abs(a[16:].mean() / b[16:].mean() - 1) < 0.02


def test_streams_are_pure_functions_of_index_and_uniform():
    key = stream_key(7, "node")
    idx = np.arange(200000, dtype=np.uint64)
    u = uniforms(key, idx, 0, 2)
    assert u.min() >= 0 and u.max() < 1
    assert abs(u.mean() - 0.5) < 0.005 and abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 0.01
    # Any subset, in any order, draws the same numbers.
    perm = np.random.default_rng(0).permutation(len(idx))[:1000]
    np.testing.assert_array_equal(uniform(key, idx[perm], 1), u[perm, 1])
    assert not np.array_equal(uniform(stream_key(7, "other"), idx[:100], 0), u[:100, 0])


def test_camera_kernel_matches_the_reference_sampler(cornell_scene):
    """The jitted camera rays equal the numpy reference: stratified jitter (+ toroidal shift when spp
    is not a square), keyed by (seed, pixel, sample)."""
    import math

    from lightnet.render.camera_kernels import camera_rays
    from lightnet.render.filters import PixelFilter
    from helpers.oracles import film_directions, pixel_offsets

    box = PixelFilter.from_desc(None)  # the box filter: the stratified offsets as they are

    cam = cornell_scene.camera
    key = stream_key(3, "renderer")
    for spp in (4, 5):
        x0, y0, w, h = 40, 70, 6, 3
        ys, xs = np.mgrid[y0:y0 + h, x0:x0 + w]
        ox, oy, sid = pixel_offsets(key, (ys * cam.width + xs).ravel(), spp)
        px, py = np.repeat(xs.ravel(), spp) + ox, np.repeat(ys.ravel(), spp) + oy
        d_ref = film_directions(cam, px, py)
        m = w * h * spp
        o, d, sid2 = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, np.uint64)
        gx = math.ceil(math.sqrt(spp))
        gy = math.ceil(spp / gx)
        camera_rays(key, x0, y0, w, h, cam.width, cam.height, spp, 0, spp, gx, gy, gx * gy != spp, cam.tan_x, cam.tan_y,
                    np.ascontiguousarray(cam.to_world[:3, :3]), cam.origin, o, d, sid2,
                    box.kind, box.radius, box.values, box.cumulative)
        np.testing.assert_array_equal(sid2, sid)
        np.testing.assert_allclose(d, d_ref, atol=1e-12)
        np.testing.assert_array_equal(o, np.broadcast_to(cam.origin, o.shape))
        o2, d2 = cam.generate_rays(px, py)   # the same film_direction: bit for bit
        np.testing.assert_array_equal(d2, d)
        np.testing.assert_array_equal(o2, o)
    # Each sample of a 2x2-stratified pixel falls in its own quarter.
    ox, oy, _ = pixel_offsets(key, np.arange(50, dtype=np.uint64), 4)
    q = (ox >= 0.5).astype(int) + 2 * (oy >= 0.5)
    assert (np.sort(q.reshape(50, 4), axis=1) == [0, 1, 2, 3]).all()


def test_sample_passes_bound_memory_without_changing_the_image(tmp_path, monkeypatch):
    import lightnet.render.renderer as renderer_module

    sc = load_scene(scene_file(tmp_path, 32))
    whole = render(sc, "pathtrace", spp=5, tile_size=16)
    monkeypatch.setattr(renderer_module, "MAX_PASS_SAMPLES", 2 * 16 * 16)  # 2 samples per pass
    passes = render(sc, "pathtrace", spp=5, tile_size=16)
    # Same samples; only the order of the per-pixel sums differs.
    np.testing.assert_allclose(passes, whole, rtol=1e-12, atol=1e-15)
    assert not np.array_equal(passes, render(sc, "pathtrace", spp=4, tile_size=16))


def test_the_image_does_not_depend_on_the_scene_unit(tmp_path):
    """Scaling the whole Cornell box by 10^4 changes no radiance; ray offsets must scale with it."""
    import copy

    doc = scene_doc(width=32)
    big = copy.deepcopy(doc)
    s = np.diag([1e4, 1e4, 1e4, 1.0])
    for sh in big["shapes"]:
        sh["to_world"] = (s @ np.array(sh["to_world"])).tolist()
    cam = np.array(big["camera"]["to_world"])
    cam[:3, 3] *= 1e4
    big["camera"]["to_world"] = cam.tolist()
    a = render(load_scene(write_scene(tmp_path, doc, "unit.yaml")), "direct", spp=4)
    b = render(load_scene(write_scene(tmp_path, big, "big.yaml")), "direct", spp=4)
    assert np.abs(a - b).mean() / a.mean() < 1e-3
