"""Issue 24, item 3: the Python API (lightnet.render / load_scene / load_network, docs/python-api.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import lightnet
from lightnet.network import build_network, load_manifest
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene as load_scene_file

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "examples" / "cornell-box" / "scene.yaml"


def _reference(scene, network: str, spp: int, seed: int = 0):
    manifest = load_manifest(network)
    net = build_network(manifest, scene, seed=seed, threads=2)
    net.setup()
    try:
        return Renderer(scene, net, RenderSettings(spp=spp, seed=seed, threads=2)).render().image
    finally:
        net.close()


def test_import_stays_light():
    code = ("import sys, lightnet; lightnet.__version__; "
            "print(sorted(m for m in ('numpy', 'numba', 'redis', 'fastapi', 'httpx', 'lightnet.api') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_render_a_path_equals_the_renderer():
    img = lightnet.render(CORNELL, network="direct", spp=2, width=24, height=16, threads=2)
    assert isinstance(img, np.ndarray) and img.shape == (16, 24, 3)
    doc = yaml.safe_load(CORNELL.read_text())
    doc["camera"].update(width=24, height=16)
    scene = lightnet.load_scene(doc, base_dir=CORNELL.parent)
    np.testing.assert_array_equal(img, _reference(scene, "direct", 2))
    assert img.max() > 0


def test_render_a_dict_and_defines_change_what_they_name():
    doc = yaml.safe_load(CORNELL.read_text())
    small = lightnet.render(doc, network="direct", spp=1, defines={"camera.width": 8, "camera.height": 8})
    assert small.shape == (8, 8, 3)
    # a manifest define reaches the op: more shadow rays per request give another (less noisy) image
    one = lightnet.render(doc, "direct", 1, width=16, height=16, defines=["nodes.direct.params.samples=1"])
    four = lightnet.render(doc, "direct", 1, width=16, height=16, defines=["nodes.direct.params.samples=4"])
    assert not np.array_equal(one, four) and abs(one.mean() - four.mean()) < 0.1 * four.mean()
    with pytest.raises(lightnet.LightnetError, match="nodes.direct.params.samples"):
        lightnet.render(doc, "direct", 1, width=8, height=8, defines={"nodes.direct.params.samples": 0})


def test_the_callable_package_keeps_the_renderer_reachable():
    import lightnet.render.renderer as module
    assert lightnet.render.Renderer is module.Renderer
    assert callable(lightnet.render)


@pytest.mark.parametrize("kwargs, said", [
    ({"network": "pathtrac"}, "did you mean 'pathtrace'?"),
    ({"defines": {"camera.fov": -3}}, "camera.fov: must be > 0"),
    ({"defines": {"cmaera.fov": 3}}, "cmaera.fov: a define starts with a scene key"),
    ({"defines": {"shapes.99.material": "white"}}, "shapes.99: no item '99'"),
    ({"spp": 0}, "spp: must be an integer from 1"),
])
def test_bad_arguments_name_the_field(kwargs, said):
    with pytest.raises(lightnet.LightnetError, match=None) as e:
        lightnet.render(CORNELL, **{"network": "direct", **kwargs})
    assert said in str(e.value)


def test_the_docs_example_runs(tmp_path):
    """docs/python-api.md's example, run as written (from the repository root)."""
    text = (REPO / "docs" / "python-api.md").read_text()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    out = subprocess.run([sys.executable, "-c", block], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert "(64, 64, 3)" in out.stdout


def test_load_scene_of_a_file_is_the_scene_loader():
    a = lightnet.load_scene(CORNELL)
    b = load_scene_file(CORNELL)
    assert a.camera.width == b.camera.width and len(a.desc.shapes) == len(b.desc.shapes)


def _register_slow_op():
    """Op ``test24_slow_setup``: a constant light whose setup takes 0.8 s (registered once)."""
    import time as _time

    from lightnet.lighting.facade import LightOp
    from lightnet.lighting.registry import get_op, register, op_names

    if "test24_slow_setup" in op_names():
        return get_op("test24_slow_setup")

    class SlowSetup(LightOp):
        READS = ("position",)

        def setup(self) -> None:
            _time.sleep(0.8)
            self.ready = True

        def compute(self, requests):
            assert self.ready
            return np.full((len(requests), 3), 0.25)

    register("test24_slow_setup")(SlowSetup)
    return SlowSetup


def test_a_slow_node_setup_is_announced_and_a_quick_one_is_not():
    """Item 2 (embedded): a setup that takes a while says which node it is and how long it took."""
    from lightnet.api import render_result, setup_network
    from lightnet.network import parse_manifest

    _register_slow_op()
    m = parse_manifest({"network": "slow24", "output": "sum", "nodes": {
        "quick": {"op": "direct"}, "slow": {"op": "test24_slow_setup"},
        "sum": {"op": "combine", "inputs": ["quick", "slow"]}}}, source="slow24")
    scene = lightnet.load_scene(CORNELL, width=8, height=8)
    notes = []
    net = build_network(m, scene, threads=1)
    setup_network(net, notes.append)
    net.close()
    assert notes[0] == "setting up test24_slow_setup 'slow' (node 2 of 3)..."
    assert len(notes) == 2 and notes[1].startswith("test24_slow_setup 'slow' set up in 0.")
    notes.clear()
    result = render_result(scene, m, RenderSettings(spp=1, threads=1), note=notes.append)
    assert result.image.shape == (8, 8, 3) and len(notes) == 2 and result.phases["lighting setup"] >= 0.8
