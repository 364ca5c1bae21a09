"""Issue 22, item 1: gi.yaml converges. Its indirect light is a final gather per camera sample
into the irradiance cache (``final_gather``), so its 8x8-block error against the Cornell box
reference falls from 16 to 64 spp, where the cache interpolated at the camera hit (the classic
mode, gi.yaml before) stays at its floor; and the gathered image is still a pure function of
(scene, manifest, seed), whatever the threads and tiles."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from helpers.gi_scenes import block_p95
from helpers.scene_docs import CORNELL, reference, scene_doc
from lightnet.lighting.bundle import RequestBundle
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import Scene, parse_scene

SIZE = 64


def cornell(size: int = SIZE) -> Scene:
    return Scene(parse_scene(scene_doc(CORNELL, size), CORNELL.parent))


def small_ref(size: int = SIZE) -> np.ndarray:
    # A box-filtered pixel of the small image is the mean of its (256/size)^2 reference pixels.
    f = 256 // size
    return reference("full").reshape(size, f, size, f, 3).mean(axis=(1, 3))


def classic(doc: dict) -> dict:
    """gi.yaml as it was before issue 22: the cache interpolated at the camera hit."""
    doc = copy.deepcopy(doc)
    doc["nodes"]["indirect"].update(inputs=["gather"], params={"a": 0.4, "M": 10, "N": 30, "gradient_limit": True})
    doc["nodes"]["direct"]["params"] = {"samples": 1}
    return doc


def p95s(scene, manifest, spps, seeds=1) -> list[float]:
    ref = small_ref()
    out = []
    for spp in spps:
        vals = []
        for seed in range(seeds):
            net = build_network(manifest, scene, seed=seed)
            net.setup()
            vals.append(block_p95(Renderer(scene, net, RenderSettings(spp=spp, seed=seed, threads=2)).render().image, ref))
        out.append(float(np.mean(vals)))
    return out


@pytest.mark.slow
def test_block_error_falls_from_16_to_64_spp():
    sc = cornell()
    gi16, gi64 = p95s(sc, load_manifest("gi"), (16, 64))
    old16, old64 = p95s(sc, parse_manifest(classic(load_manifest("gi").raw)), (16, 64))
    # Noise falls as 1/sqrt(spp), half at 4x the samples; what is left at 64 spp is mostly the
    # global photon map's bias (+0.3 to +0.5 % over most blocks) and the light's anti-aliased
    # edge, so the p95 falls less (measured 1.19 % -> 0.93 %, seed 0).
    assert gi64 < 0.85 * gi16, (gi16, gi64)
    # The classic cache's frozen error does not fall: its floor is what this issue removes.
    assert old64 > 0.85 * old16, (old16, old64)
    assert gi64 < 0.6 * old64, (gi64, old64)


def test_gathered_image_is_the_same_for_any_threads_and_tiles():
    sc = cornell(24)
    doc = copy.deepcopy(load_manifest("gi").raw)
    doc["nodes"]["global"]["params"].update(photons=5000, chunk_size=2500)
    doc["nodes"]["indirect"]["params"].update(M=4, N=8)
    m = parse_manifest(doc)
    net = build_network(m, sc, seed=3)
    net.setup()
    a = Renderer(sc, net, RenderSettings(spp=2, seed=3, threads=1, tile_size=8)).render().image
    b = Renderer(sc, net, RenderSettings(spp=2, seed=3, threads=3, tile_size=16)).render().image
    fresh = build_network(m, sc, seed=3)
    fresh.setup()
    c = Renderer(sc, fresh, RenderSettings(spp=2, seed=3, threads=2, tile_size=32)).render().image
    assert np.array_equal(a, b) and np.array_equal(a, c)
    # Each request's answer depends on that request only: a bundle and its halves agree.
    ig = net.nodes["indirect"]
    rng = np.random.default_rng(0)
    n = 200
    pos = np.column_stack([rng.uniform(-0.9, 0.9, n), np.full(n, -1.0 + 1e-4), rng.uniform(-0.9, 0.9, n)])
    req = RequestBundle(pos, np.tile([0.0, 1.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)),
                        np.zeros(n, dtype=np.int32), np.arange(n, dtype=np.uint64) * np.uint64(7))
    whole = ig.compute(req)
    parts = np.concatenate([ig.compute(req.subset(slice(0, 77))), ig.compute(req.subset(slice(77, n)))])
    assert np.array_equal(whole, parts)
    assert whole.mean() > 0   # the floor does receive indirect light


def test_extra_inputs_need_final_gather():
    from lightnet.errors import ValidationError

    doc = classic(load_manifest("gi").raw)
    doc["nodes"]["indirect"]["inputs"] = ["gather", "direct", "caustics"]
    with pytest.raises(ValidationError, match="nodes.indirect.params: final_gather"):
        build_network(parse_manifest(doc), cornell(8))
