"""Every preset renders the same image whatever unit the scene is modelled in (issue 13, item 1).

The caustics scene (glass and mirror spheres, so both photon maps and the irradiance cache have
work) is scaled by 1e-3 .. 1e4, all lengths, light radiance unchanged: radiance is then the same
at every pixel, so the images must agree. Search radii and spacings are fractions of the scene's
diagonal in the presets, so they scale with it; a world-unit radius would not (checked too).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from lightnet.errors import ValidationError
from lightnet.lighting.lengths import resolve_length
from lightnet.network import build_network, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene

from helpers.scaled_scenes import scale_scene_doc
from helpers.scene_docs import CAUSTICS, NETWORKS, scene_doc, write_scene

SIZE, SPP = 24, 2
SCALES = (1e-3, 1e2, 1e3, 1e4)
PRESETS = ("direct", "pathtrace", "caustics", "photon-gi", "gi")


def caustics_doc(scale: float) -> dict:
    return scale_scene_doc(scene_doc(CAUSTICS, SIZE), scale)


def preset(name: str, photon_fraction: float = 0.1) -> dict:
    """The preset as shipped, with a tenth of its photons to keep the test fast (radii, k and every
    other param as shipped: the invariance does not depend on the photon count)."""
    doc = yaml.safe_load((NETWORKS / f"{name}.yaml").read_text())
    for node in doc["nodes"].values():
        if node["op"] == "photonmap":
            node["params"]["photons"] = max(1000, int(node["params"]["photons"] * photon_fraction))
    return doc


def render(scene, manifest_doc: dict, seed: int = 0) -> np.ndarray:
    net = build_network(parse_manifest(manifest_doc), scene, seed=seed)
    net.setup()
    try:
        return Renderer(scene, net, RenderSettings(spp=SPP, seed=seed, threads=2)).render().image
    finally:
        net.close()


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("scaled")
    return {s: load_scene(write_scene(d, caustics_doc(s), f"s{s:g}.yaml")) for s in (1.0,) + SCALES}


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_renders_the_same_image_at_any_scale(scenes, name):
    doc = preset(name)
    unit = render(scenes[1.0], doc)
    # The noise level: the same render with another seed.
    noise = np.sqrt(((render(scenes[1.0], doc, seed=1) - unit) ** 2).mean())
    assert noise > 0
    for s in SCALES:
        img = render(scenes[s], doc)
        rel = img.mean(axis=(0, 1)) / unit.mean(axis=(0, 1)) - 1
        rmse = np.sqrt(((img - unit) ** 2).mean())
        assert np.abs(rel).max() < 0.005, f"{name} x{s:g}: image mean off by {rel * 100} %"
        assert rmse < 0.2 * noise, f"{name} x{s:g}: RMSE {rmse:.4g} against noise {noise:.4g}"


def test_a_world_radius_does_not_scale_and_is_reported_as_given(scenes):
    # The explicit absolute form means what it says at every scale: with {world: 0.05} the scene
    # scaled by 100 gets a radius 100x smaller relative to itself, and a different image.
    doc = preset("caustics", 0.05)
    doc["nodes"]["caustic"]["params"]["max_radius"] = {"world": 0.05}
    unit, big = render(scenes[1.0], doc), render(scenes[1e2], doc)
    assert np.sqrt(((big - unit) ** 2).mean()) > 0.01
    assert resolve_length({"world": 0.05}, scenes[1e2]) == 0.05
    assert resolve_length(0.05, scenes[1e2]) == 0.05
    assert resolve_length({"scene": 0.01}, scenes[1e2]) == pytest.approx(0.01 * scenes[1e2].extent)


@pytest.mark.parametrize("value, message", [
    ({"meters": 1}, "a length is a number (world units), {scene: f}"),
    ({"scene": 0}, "scene: must be > 0, got 0"),
    ({"world": -1.0}, "world: must be > 0"),
    ({"scene": "big"}, "scene: expected a number, got str"),
    ({"scene": 0.1, "world": 1}, "a length is a number"),
    ({"world": float("nan")}, "world: must be a finite number"),
])
def test_bad_lengths_are_named(value, message):
    doc = {"output": "a", "nodes": {"a": {"op": "photonmap", "params": {"max_radius": value}}}}
    with pytest.raises(ValidationError) as exc:
        parse_manifest(copy.deepcopy(doc))
    assert any(p.startswith(f"nodes.a.params.max_radius: {message}") for p in exc.value.problems), exc.value.problems


def test_irradiance_cache_spacings_take_both_forms(scenes):
    from lightnet.lighting.facade import NodeContext
    from lightnet.lighting.irradiance.gradients import IrradianceGradients

    sc = scenes[1e2]
    def op(**kw):
        return IrradianceGradients(sc, kw, [None], NodeContext(name="ig"))

    d = op()
    assert d.min_spacing == pytest.approx(0.005 * sc.extent) and d.max_spacing == pytest.approx(0.15 * sc.extent)
    w = op(min_spacing={"world": 1.0}, max_spacing=30.0)
    assert (w.min_spacing, w.max_spacing) == (1.0, 30.0)
    # One rule for ops built directly and from manifests: leave a param out for its default; None
    # is a value only where the default is none, so here it is refused, naming the param.
    with pytest.raises(ValueError, match=r"min_spacing: expected float or dict, got NoneType None"):
        op(min_spacing=None)
    with pytest.raises(ValueError, match="min_spacing"):
        op(min_spacing={"scene": 0.2}, max_spacing={"scene": 0.1})


def test_a_radius_derived_from_the_photon_density(scenes):
    # {photons: c}: c times the median radius holding k photons around the stored photons; scale
    # free by construction, and resolved by the map itself once it is built.
    doc = preset("caustics", 0.05)
    doc["nodes"]["caustic"]["params"]["max_radius"] = {"photons": 1.5}
    net = build_network(parse_manifest(doc), scenes[1.0])
    net.setup()
    op = net.nodes["caustic"]
    r_k = op.map.probe_density(op.params["k"], np.inf)[1]
    assert op.max_radius == pytest.approx(1.5 * np.median(r_k[np.isfinite(r_k)]))
    assert op.stats["max_radius"] == op.max_radius and "sparse" not in op.warnings._messages
    unit, big = render(scenes[1.0], doc), render(scenes[1e3], doc)
    assert np.abs(big.mean(axis=(0, 1)) / unit.mean(axis=(0, 1)) - 1).max() < 0.005
    # Only a photon map knows its photons: the irradiance cache's spacings refuse the form.
    bad = {"output": "a", "nodes": {"g": {"op": "direct"}, "a": {"op": "irradiance_gradients", "inputs": ["g"],
                                                                "params": {"min_spacing": {"photons": 1}}}}}
    with pytest.raises(ValidationError) as exc:
        parse_manifest(bad)
    assert any("min_spacing: a length is a number" in p for p in exc.value.problems), exc.value.problems
