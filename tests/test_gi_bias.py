"""Issue 22, item 2: gi and photon-gi have no systematic bias. Averaged over 4 seeds, no 8x8 block
of either is off by more than 3 % from a 4096-spp path-traced reference, on a diffuse sphere
resting on a floor under an area light (its contact shadow, the floor-wall corner). The
reference, tests/data/gi_bias_ball_64.npy (float32 RGB; EXR files are git-ignored), is pathtrace.yaml at
4096 spp, seed 9999, written by ``bench/gi_convergence.py --scene ball --size 64 --save-ref ...``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers.gi_scenes import block_errors, sphere_on_floor_doc
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import Scene, parse_scene

REF = Path(__file__).parent / "data" / "gi_bias_ball_64.npy"
SEEDS = 4


def ball(tmp_path) -> Scene:
    return Scene(parse_scene(sphere_on_floor_doc(64), tmp_path))


def seed_mean(scene, manifest, spp: int) -> np.ndarray:
    imgs = []
    for seed in range(SEEDS):
        net = build_network(manifest, scene, seed=seed)
        net.setup()
        imgs.append(Renderer(scene, net, RenderSettings(spp=spp, seed=seed, threads=2)).render().image)
        net.close()
    return np.mean(imgs, axis=0)


@pytest.mark.slow
@pytest.mark.parametrize("network", ["gi", "photon-gi"])
def test_no_block_is_off_by_more_than_3_percent(tmp_path, network):
    ref = np.load(REF).astype(np.float64)
    err = block_errors(seed_mean(ball(tmp_path), load_manifest(network), 16), ref, blur=False)
    worst = np.unravel_index(np.argmax(np.abs(err)), err.shape)
    assert np.abs(err).max() <= 0.03, f"block {worst} off by {err[worst] * 100:+.1f} %"


@pytest.mark.slow
def test_the_classic_cache_fails_the_same_check(tmp_path):
    """The check can fail: the cache interpolated at the camera hit (final_gather 0, gi.yaml before
    issue 22) over-brightens the contact shadow by more than 3 %."""
    doc = load_manifest("gi").raw
    doc = {**doc, "nodes": {**doc["nodes"], "indirect": {**doc["nodes"]["indirect"], "inputs": ["gather"],
                                                          "params": {"a": 0.4, "M": 10, "N": 30, "gradient_limit": True}},
                            "direct": {"op": "direct", "params": {"samples": 1}}}}
    ref = np.load(REF).astype(np.float64)
    err = block_errors(seed_mean(ball(tmp_path), parse_manifest(doc), 16), ref, blur=False)
    assert err.max() > 0.03
