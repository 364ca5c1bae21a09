"""Each op in its own file (item 4 of "One house"): builtins are discovered, not listed; each
registers on its file's last line; repr(op) names the op, the node and its non-default params."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from lightnet.lighting.facade import NodeContext
from lightnet.lighting.registry import builtin_modules, get_op, op_names

LIGHTING = Path(__file__).resolve().parents[1] / "shared" / "lightnet" / "lighting"


def test_every_module_of_the_lighting_tree_is_discovered():
    files = {".".join(("lightnet", "lighting") + p.relative_to(LIGHTING).with_suffix("").parts)
             for p in LIGHTING.rglob("*.py")}
    assert set(builtin_modules()) == files
    assert {"combine", "direct", "irradiance_gradients", "pathtrace", "photonmap"} <= set(op_names())


def test_a_new_module_in_the_tree_is_an_op_without_being_listed(tmp_path):
    # A namespace package spans every folder on its path: one more folder holds a new builtin.
    extra = tmp_path / "lightnet" / "lighting"
    extra.mkdir(parents=True)
    (extra / "extra_op.py").write_text(
        "import numpy as np\nfrom lightnet.lighting.facade import LightOp\n"
        "from lightnet.lighting.registry import register\n\n\n"
        "class Extra(LightOp):\n    def compute(self, requests):\n        return np.zeros((len(requests), 3))\n\n\n"
        "register('test_extra')(Extra)\n")
    code = ("import sys, lightnet.lighting as L\n"
            f"L.__path__.append({str(extra)!r})\n"
            "from lightnet.lighting.registry import get_op\nprint(get_op('test_extra').__module__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "lightnet.lighting.extra_op", r.stderr


def test_each_builtin_registers_on_its_files_last_line():
    for name in ("combine", "direct", "irradiance_gradients", "pathtrace", "photonmap"):
        cls = get_op(name)
        src = Path(sys.modules[cls.__module__].__file__).read_text().rstrip().splitlines()
        assert src[-1] == f'register("{name}")({cls.__name__})', name


def test_repr_shows_the_node_and_what_differs_from_the_defaults(cornell_scene):
    op = get_op("photonmap")(cornell_scene, {"map": "caustic", "photons": 20000, "k": 100}, [], NodeContext("caustics"))
    assert repr(op) == "<photonmap 'caustics' map='caustic' photons=20000>"   # k = 100 is the default
    d = get_op("direct")(cornell_scene, {}, [], NodeContext("d"))
    c = get_op("combine")(cornell_scene, {"weights": [1, 0.5]}, [d, d], NodeContext("sum"))
    assert repr(c) == "<combine 'sum' weights=[1, 0.5] inputs=d,d>"
    long = get_op("combine")(cornell_scene, {"weights": [0.125] * 40}, [d] * 40, NodeContext("s"))
    assert len(repr(long)) <= 122 and repr(long).endswith("...>")
