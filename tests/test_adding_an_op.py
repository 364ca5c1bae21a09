"""The example of docs/architecture.md, "Adding an op", kept as a test: an op written exactly as the
section says (its file, the parameter table, compute, a memory estimate, registration at the end),
used in a manifest and rendered embedded. Its light is a constant, so the image is known exactly."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.scene_docs import scene_file
from lightnet.errors import ValidationError
from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import REQUEST_BYTES, Check, LightOp, NodeContext, Param
from lightnet.lighting.registry import get_op, register
from lightnet.network import build_network, parse_manifest
from lightnet.network.memory import estimate
from lightnet.render import Renderer, RenderSettings
from lightnet.scene import load_scene


# --- the op, as the section writes it: the parameter table, the code, registration at the end --

def _rgb_problem(v: list) -> str | None:
    if len(v) != 3 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and 0 <= x <= 1e6 for x in v):
        return "must be three numbers in 0..1e6"
    return None


class Constant(LightOp):
    """The same radiance toward every request: a test light, and the example of "Adding an op"."""

    PARAMS = {"radiance": Param(list, [1.0, 1.0, 1.0], "RGB radiance sent toward every request",
                                Check("of 3 numbers in 0..1e6", _rgb_problem))}
    INPUTS = (0, 0)

    def __init__(self, scene, params, inputs, ctx):
        super().__init__(scene, params, inputs, ctx)
        self.radiance = np.array(self.params["radiance"], dtype=np.float64)

    def compute(self, requests: RequestBundle) -> np.ndarray:
        # A pure function of the requests: the same answer however the rows are bundled or placed.
        return np.tile(self.radiance, (len(requests), 1))

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        return [("radiance", rows * threads * REQUEST_BYTES, "its (rows, 3) answer")]


register("test_constant")(Constant)


# --- the tests --------------------------------------------------------------------------------

C = [0.25, 0.5, 0.125]   # binary fractions: a sum of n of them divided by n is exact


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return load_scene(scene_file(tmp_path_factory.mktemp("adding-an-op"), 16))


def _render(scene, manifest: dict) -> np.ndarray:
    net = build_network(parse_manifest(manifest), scene, threads=2)
    net.setup()
    try:
        return Renderer(scene, net, RenderSettings(spp=4, threads=2, seed=0)).render().image
    finally:
        net.close()


def test_the_registered_op_is_found_and_described():
    assert get_op("test_constant") is Constant and Constant.OP_NAME == "test_constant"
    op = Constant(None, {"radiance": C}, [], NodeContext("sky"))
    assert repr(op) == "<test_constant 'sky' radiance=[0.25, 0.5, 0.125]>"
    assert repr(Constant(None, {}, [], NodeContext("sky"))) == "<test_constant 'sky'>"   # defaults not shown


def _constant(rgb) -> dict:
    return {"output": "c", "nodes": {"c": {"op": "test_constant", "params": {"radiance": rgb}}}}


def test_a_manifest_renders_exactly_the_constant(scene):
    image = _render(scene, _constant(C))
    # The renderer adds the emission it sees itself: a network of no light shows only the lamp,
    # and one of radiance 1 how much of each pixel sees a surface (k of its 4 samples).
    lamp = _render(scene, _constant([0, 0, 0]))
    cover = _render(scene, _constant([1, 1, 1]))
    lit = (lamp == 0).all(axis=2)
    assert ((cover[lit] == 1).all(axis=1)).mean() > 0.6   # a 16 x 16 image: a fifth of it is edges
    np.testing.assert_array_equal(image[lit], cover[lit] * C)
    assert (image[~lit] > lamp[~lit]).all()  # the lamp's pixels get the constant on top of the emission
    # Used as any op's input: combine's weight applies to it.
    doubled = _render(scene, {"output": "s", "nodes": {
        "s": {"op": "combine", "inputs": ["c"], "params": {"weights": [2]}},
        "c": {"op": "test_constant", "params": {"radiance": C}}}})
    np.testing.assert_array_equal(doubled[lit], cover[lit] * np.multiply(C, 2))


def test_its_param_check_and_memory_estimate_are_the_builders(scene):
    with pytest.raises(ValidationError, match=r"nodes\.c\.params\.radiance: must be three numbers in 0\.\.1e6"):
        parse_manifest({"output": "c", "nodes": {"c": {"op": "test_constant", "params": {"radiance": [1, 2]}}}})
    m = parse_manifest({"output": "c", "nodes": {"c": {"op": "test_constant"}}})
    mine = [(i.param, i.bytes) for i in estimate(m, scene, threads=3) if i.node == "c"]
    assert mine == [("radiance", 65536 * 3 * REQUEST_BYTES)]
