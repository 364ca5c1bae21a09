"""Images against Mitsuba 3's 8192-spp references: no bias (means within 1 %), noise no worse than
1.25x Mitsuba's own RMSE at the same spp (table in ../shared/reference/README.md)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.scene_docs import MITSUBA_RMSE, reference
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings

SPP = 16


def render_cornell(scene, network: str, spp: int, seed: int = 0) -> np.ndarray:
    net = build_network(load_manifest(network), scene, seed=seed)
    net.setup()
    return Renderer(scene, net, RenderSettings(spp=spp, seed=seed)).render().image


@pytest.mark.parametrize("network,ref", [("direct", "direct"), ("pathtrace", "full")])
def test_cornell_against_mitsuba(cornell_scene, network, ref):
    r = reference(ref)
    img = render_cornell(cornell_scene, network, SPP)
    assert img.shape == r.shape
    rel = img.mean(axis=(0, 1)) / r.mean(axis=(0, 1)) - 1
    assert np.all(np.abs(rel) < 0.01), f"per-channel mean error {rel}"
    rmse = float(np.sqrt(np.mean((img - r) ** 2)))
    # The reference's own noise (8192 spp) is included in this RMSE, which only makes the bound stricter.
    bound = 1.25 * MITSUBA_RMSE[ref][SPP]
    assert rmse <= bound, f"RMSE {rmse:.4f} > {bound:.4f}"


def test_light_and_walls_where_the_reference_has_them(cornell_scene):
    """Orientation: the light at the top, the red wall on the left, the green wall on the right."""
    img = render_cornell(cornell_scene, "direct", 4)
    light = img[34:39, 110:145]
    assert np.allclose(light, [18.387, 13.9873, 6.75357])  # the emitter's radiance, seen directly
    left, right = img[128, 10], img[128, 245]
    assert left[0] > 3 * left[1] and right[1] > 2 * right[0]
