"""Photon maps say so, once, where their input is outside what they handle well (issue 13, item 4):
an empty map, a search radius that holds fewer than k/4 photons at most lookups, and one wider than
a tenth of the scene. One line each on stderr and in the render's stats."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np
import pytest
import yaml

from helpers.scene_docs import CAUSTICS, REPO, scene_doc, scene_file, write_scene
from lightnet.lighting.diagnostics import network_warnings
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.photons.photonmap import PhotonMapOp
from lightnet.network import build_network, parse_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene


def photon_op(scene, **params) -> PhotonMapOp:
    op = PhotonMapOp(scene, params, [], NodeContext(name="pm", seed=0))
    op.setup()
    return op


def codes(op) -> set[str]:
    return set(op.warnings._messages)


@pytest.fixture(scope="module")
def caustics_scene(tmp_path_factory):
    return load_scene(scene_file(tmp_path_factory.mktemp("c"), 16, src=CAUSTICS))


def test_empty_caustic_map_says_so_once_and_in_the_render_stats(tmp_path, caplog):
    sc = load_scene(scene_file(tmp_path, 16))
    manifest = parse_manifest({"output": "total", "nodes": {
        "direct": {"op": "direct"},
        "caustic": {"op": "photonmap", "params": {"map": "caustic", "photons": 1000}},
        "total": {"op": "combine", "inputs": ["direct", "caustic"]}}})
    net = build_network(manifest, sc, memo=True)    # memo: the warnings are found through wrappers
    with caplog.at_level(logging.WARNING, logger="lightnet.lighting"):
        net.setup()
        result = Renderer(sc, net, RenderSettings(spp=1, threads=2, aovs=True)).render()
    lines = [r.getMessage() for r in caplog.records if "caustic" in r.getMessage()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("lightnet: warning: photonmap 'caustic': the caustic map (L S+ D) is empty")
    assert "no mirror or glass" in lines[0]
    assert result.warnings == lines
    # Another setup (another render) says it once more, not twice.
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lightnet.lighting"):
        net.setup()
    assert len(caplog.records) == 1 and network_warnings(net) == lines


def test_cli_prints_the_warning_once_on_stderr(tmp_path):
    scene = scene_file(tmp_path, 16)
    out = tmp_path / "o.exr"
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene), "--network", "caustics",
                        "--spp", "1", "-q", "-o", str(out)], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert p.returncode == 0, p.stderr
    hits = [ln for ln in p.stderr.splitlines() if ln.startswith("lightnet: warning: photonmap 'caustic'")]
    assert len(hits) == 1 and "is empty" in hits[0], p.stderr
    assert out.exists()


def test_a_map_that_stores_nothing_although_specular_materials_exist(tmp_path):
    # A mirror material no shape uses: the map is shot (materials count conservatively) but every
    # photon stays diffuse-only, so nothing is stored.
    doc = scene_doc(width=8)
    doc["materials"]["unused-mirror"] = {"type": "mirror", "reflectance": [0.9, 0.9, 0.9]}
    op = photon_op(load_scene(write_scene(tmp_path, doc)), map="caustic", photons=2000)
    assert op.stats["photons_shot"] == 2000 and op.stats["photons_stored"] == 0
    assert codes(op) == {"empty"}
    assert "none of the 2000 photons shot was stored" in op.warnings.messages[0]


def test_a_radius_too_small_for_the_photon_density_is_reported(caustics_scene):
    small = photon_op(caustics_scene, map="global", photons=5000, k=50, max_radius={"world": 0.01})
    assert "sparse" in codes(small)
    assert small.stats["probe_sparse_fraction"] > 0.5
    msg = next(m for m in small.warnings.messages if "k/4" in m)
    assert "fewer than k/4 = 12.5 photons" in msg and "{scene: " in msg
    fine = photon_op(caustics_scene, map="global", photons=5000, k=50, max_radius={"scene": 0.1})
    assert "sparse" not in codes(fine) and fine.stats["probe_sparse_fraction"] < 0.5


def test_a_radius_wider_than_a_tenth_of_the_scene_is_reported(caustics_scene):
    wide = photon_op(caustics_scene, map="global", photons=2000, k=20, max_radius={"scene": 0.15})
    assert "wide" in codes(wide)
    assert "wider than a tenth of the scene" in " ".join(wide.warnings.messages)
    assert "wide" not in codes(photon_op(caustics_scene, map="global", photons=2000, k=20,
                                         max_radius={"scene": 0.09}))


def test_a_world_radius_in_a_scene_modelled_in_centimetres_is_reported(tmp_path):
    # The issue's case: the presets' old caustic radius, 0.05 world units, in the caustics scene
    # modelled 100x larger holds almost no photon.
    from test_scale_invariance import caustics_doc

    sc = load_scene(write_scene(tmp_path, caustics_doc(100.0)))
    op = photon_op(sc, map="caustic", photons=200_000, k=100, max_radius=0.05)
    assert "sparse" in codes(op) and op.stats["probe_median_photons"] < 2
    rel = photon_op(sc, map="caustic", photons=200_000, k=100, max_radius={"scene": 0.05})
    assert "sparse" not in codes(rel)
    assert np.isclose(rel.stats["photons_stored"], op.stats["photons_stored"])


def test_shipped_presets_raise_no_radius_warnings_on_the_caustics_scene(caustics_scene):
    for name in ("caustics", "photon-gi", "gi"):
        doc = yaml.safe_load((REPO / "networks" / f"{name}.yaml").read_text())
        net = build_network(parse_manifest(doc), caustics_scene)
        net.setup()
        assert network_warnings(net) == [], (name, network_warnings(net))
