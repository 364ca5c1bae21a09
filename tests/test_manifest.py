"""Network manifests: validation messages, presets, and the builder wiring nodes together."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from helpers.scene_docs import EXAMPLES, NETWORKS
from lightnet.errors import ValidationError
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.registry import get_op
from lightnet.network import build_network, load_manifest, parse_manifest


def problems(doc) -> list[str]:
    with pytest.raises(ValidationError) as e:
        parse_manifest(doc)
    return e.value.problems


def test_presets_load():
    for name in ("direct", "pathtrace"):
        m = load_manifest(NETWORKS / f"{name}.yaml")
        assert m.output in m.nodes
    assert load_manifest("direct").name == "direct"  # bare preset name


def test_unknown_op_and_param():
    p = problems({"output": "a", "nodes": {"a": {"op": "raytrace"}}})
    assert len(p) == 1 and p[0].startswith("nodes.a.op: unknown op 'raytrace' (known: ")
    p = problems({"output": "a", "nodes": {"a": {"op": "direct", "params": {"sampels": 4}}}})
    assert p == ["nodes.a.params.sampels: unknown param for op 'direct' (known: samples)"]


def test_bad_param_type_and_range():
    p = problems({"output": "a", "nodes": {"a": {"op": "direct", "params": {"samples": "four"}}}})
    assert p == ["nodes.a.params.samples: expected int, got str 'four'"]
    p = problems({"output": "a", "nodes": {"a": {"op": "direct", "params": {"samples": 0}}}})
    assert p == ["nodes.a.params.samples: must be >= 1 and <= 4096, got 0"]


def test_defaults_filled_once_and_null_only_for_optional_params(cornell_scene):
    m = parse_manifest({"output": "a", "nodes": {"a": {"op": "photonmap", "params": {"k": 50, "cone_k": 2}}}})
    p = m.nodes["a"].params
    assert p["k"] == 50 and p["map"] == "global" and p["photons"] == 200_000
    assert isinstance(p["cone_k"], float)      # an int written for a float param is a float
    p = problems({"output": "a", "nodes": {"a": {"op": "direct", "params": {"samples": None}}}})
    assert p == ["nodes.a.params.samples: expected int, got NoneType None"]
    m = parse_manifest({"output": "c", "nodes": {"a": {"op": "direct"}, "b": {"op": "direct"},
                                                  "c": {"op": "combine", "inputs": ["a", "b"],
                                                        "params": {"weights": None}}}})
    assert m.nodes["c"].params == {"weights": None}     # its default: every weight 1
    # An op built directly, without a manifest, gets the same defaults and the same checks.
    ctx = NodeContext("a")
    assert get_op("pathtrace")(cornell_scene, {"rr_depth": 3}, [], ctx).params == {
        "max_depth": -1, "rr_depth": 3, "max_diffuse_bounces": -1, "light_samples": 1}
    with pytest.raises(ValueError, match=r"^k: must be >= 1 and <= 10000, got 0; filter: must be one of box, "):
        get_op("photonmap")(cornell_scene, {"k": 0, "filter": "gauss"}, [], ctx)
    with pytest.raises(ValueError, match=r"^sampels: unknown param for op 'direct' \(known: samples\)"):
        get_op("direct")(cornell_scene, {"sampels": 2}, [], ctx)


def test_an_op_module_that_fails_to_import_is_named_not_unknown(tmp_path):
    # photonmap needs kdtree_estimate: make that import fail the way a missing dependency would.
    code = ("import sys; sys.modules['lightnet.lighting.photons.kdtree_estimate'] = None\n"
            "from lightnet.cli import main\n"
            f"sys.exit(main(['render', {str(EXAMPLES / 'cornell-box' / 'scene.yaml')!r}, '--network', 'direct', "
            f"'--spp', '1', '-o', {str(tmp_path / 'x.png')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    # Discovery imports every module of lightnet.lighting, so the one named is the module that failed.
    assert ("lightnet: error: the lighting module lightnet.lighting.photons.kdtree_estimate failed to import: "
            "ModuleNotFoundError: "
            "import of lightnet.lighting.photons.kdtree_estimate halted") in r.stderr
    assert "unknown op" not in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.png").exists()


def test_missing_input_and_arity():
    p = problems({"output": "s", "nodes": {"s": {"op": "combine", "inputs": ["a", "ghost"]}, "a": {"op": "direct"}}})
    assert p == ["nodes.s.inputs[1]: unknown node 'ghost'"]
    p = problems({"output": "s", "nodes": {"s": {"op": "combine"}}})
    assert p == ["nodes.s.inputs: op 'combine' takes at least 1 input(s), got 0"]
    p = problems({"output": "a", "nodes": {"a": {"op": "direct", "inputs": ["a"]}}})
    assert any("takes exactly 0 input(s)" in x for x in p)


def test_cycle():
    p = problems({"output": "a", "nodes": {
        "a": {"op": "combine", "inputs": ["b"]},
        "b": {"op": "combine", "inputs": ["c"]},
        "c": {"op": "combine", "inputs": ["a"]}}})
    assert p == ["cycle: a -> b -> c -> a"]


def test_unused_node_and_bad_output():
    p = problems({"output": "a", "nodes": {"a": {"op": "direct"}, "b": {"op": "pathtrace"}}})
    assert p == ["nodes.b: unused (not reachable from output 'a')"]
    p = problems({"output": "z", "nodes": {"a": {"op": "direct"}}})
    assert p == ["output: unknown node 'z' (nodes: a)"]
    p = problems({"nodes": {"a": {"op": "direct"}}})
    assert p == ["output: missing (the name of the node whose result the renderer uses)"]


def test_placement_fields_validated():
    p = problems({"output": "a", "nodes": {"a": {"op": "direct", "placement": "moon", "replicas": 0}}})
    assert "nodes.a.placement: must be one of ['auto', 'cluster', 'local', 'threads'], got 'moon'" in p
    assert "nodes.a.replicas: must be an integer from 1 to 256, got 0" in p


def test_combine_weights_and_threads_placement(cornell_scene):
    m = parse_manifest({"output": "s", "nodes": {
        "s": {"op": "combine", "inputs": ["d", "d2"], "params": {"weights": [2.0, -1.0]}},
        "d": {"op": "direct", "params": {"samples": 2}},
        "d2": {"op": "direct", "params": {"samples": 2}, "placement": "threads", "threads": 2}}})
    net = build_network(m, cornell_scene, seed=3)
    net.setup()
    n = 2000
    rng = np.random.default_rng(0)
    b = RequestBundle(np.c_[rng.uniform(-0.9, 0.9, n), np.full(n, -1.0), rng.uniform(-0.9, 0.9, n)],
                      np.tile([0.0, 1.0, 0.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)),
                      np.zeros(n, np.int32), np.arange(n, dtype=np.uint64))
    d, d2 = net.nodes["d"].compute(b), net.nodes["d2"].compute(b)
    assert d.max() > 0
    # Different node names key different random streams, so d and d2 differ but have equal means.
    assert not np.array_equal(d, d2)
    np.testing.assert_allclose(net.output.compute(b), 2 * d - d2)
    # Splitting a bundle across threads must not change a node's result.
    m1 = parse_manifest({"output": "d2", "nodes": {"d2": {"op": "direct", "params": {"samples": 2}}}})
    single = build_network(m1, cornell_scene, seed=3)
    np.testing.assert_array_equal(single.output.compute(b), d2)


def test_reserved_name_infinite_params_and_cross_param_checks(cornell_scene):
    p = problems({"output": "renderer", "nodes": {"renderer": {"op": "direct"}}})
    assert p == ["nodes.renderer: the name 'renderer' is reserved (it keys the renderer's random stream)"]
    p = problems({"output": "a", "nodes": {"a": {"op": "photonmap", "params": {"max_radius": float("inf")}}}})
    assert p == ["nodes.a.params.max_radius: must be a finite number, got inf"]
    # A check that involves two params, done when the op is built, still names the node.
    m = parse_manifest({"output": "s", "nodes": {"s": {"op": "combine", "inputs": ["d"], "params": {"weights": [1, 2]}},
                                                "d": {"op": "direct"}}})
    with pytest.raises(ValidationError, match=r"nodes\.s\.params: weights: 2 weights for 1 inputs"):
        build_network(m, cornell_scene)
