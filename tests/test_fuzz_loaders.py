"""Fuzzing the scene and manifest loaders (issue 8): every input either loads or raises the
project's error type (a LightnetError), never another exception. Bounded: a fixed number of
examples each, no deadline (the machine is shared); the codec's fuzz test lives with the codec.
"""

from __future__ import annotations

import copy
import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers.scene_docs import EXAMPLES, scene_doc
from lightnet.documents import decode, parse_json, parse_yaml
from lightnet.errors import LightnetError
from lightnet.network import build_network, load_manifest, parse_manifest
from lightnet.network.memory import check_memory
from lightnet.scene import Scene, load_scene, load_scene_file, parse_scene

FUZZ = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

# Words the formats use, so mutations reach past "unknown key" into each field's own checks.
WORDS = ["camera", "materials", "shapes", "emitters", "fov", "fov_axis", "width", "height", "to_world",
         "look_at", "origin", "target", "up", "type", "reflectance", "ior", "twosided", "material", "emitter",
         "radiance", "file", "center", "radius", "name", "position", "intensity", "diffuse", "mirror",
         "dielectric", "rectangle", "cube", "sphere", "mesh", "area", "point", "smaller", "x", "matrix",
         "nodes", "output", "op", "params", "inputs", "placement", "replicas", "threads", "seed", "network",
         "direct", "pathtrace", "photonmap", "irradiance_gradients", "combine", "weights", "photons", "k",
         "chunk_size", "map", "caustic", "global", "light_samples", "M", "N", "batch_rays", "local", "cluster",
         "scene", "world", "max_radius", "renderer", "../x.ply", "x.obj", "a\0b"]

scalars = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(10 ** 45), max_value=10 ** 45),
    st.integers(min_value=-3, max_value=70_000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.sampled_from(WORDS))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=5) | st.dictionaries(st.sampled_from(WORDS) | st.text(max_size=6), c, max_size=4),
                      max_leaves=16)


def _paths(doc, prefix=()):
    """Every location in a document: (path to its container, key or index)."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else []
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


@st.composite
def mutated(draw, base: dict, n_max: int = 3):
    """``base`` with one to three values replaced, keys deleted or unknown keys added."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, n_max))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        action = draw(st.sampled_from(["replace", "replace", "delete", "add", "tweak", "tweak"]))
        old = parent[key]
        if action == "tweak" and isinstance(old, (int, float)) and not isinstance(old, bool):
            # A plausible number of the same kind: reaches the checks after the type checks.
            parent[key] = draw(st.integers(-2, 300) if isinstance(old, int) else
                               st.floats(-3, 3) | st.sampled_from([0.0, 1e-9, 1e-300, 1e12]))
        elif action == "delete":
            del parent[key]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.sampled_from(WORDS))] = draw(values)
        else:
            parent[key] = draw(values)
    return doc


def _loads_or_lightnet_error(fn, *args):
    try:
        return fn(*args)
    except LightnetError:
        return None


YAML_CHARS = "[]{}:,-&*!|>'\"#%@`?\n\t ab01.e+~<=\\\x85\u2028\ufeff"


@FUZZ
@given(st.binary(max_size=400))
def test_any_bytes_load_or_fail_cleanly(data):
    text = _loads_or_lightnet_error(decode, data, "f.yaml")
    if text is not None:
        doc = _loads_or_lightnet_error(parse_yaml, text, "f.yaml")
        _loads_or_lightnet_error(parse_scene, doc, Path("."), "f.yaml")
        _loads_or_lightnet_error(parse_json, text, "f.json")
        _loads_or_lightnet_error(parse_manifest, doc, "f.yaml")


@FUZZ
@given(st.text(alphabet=YAML_CHARS, max_size=300))
def test_yaml_syntax_soup_loads_or_fails_cleanly(text):
    doc = _loads_or_lightnet_error(parse_yaml, text, "f.yaml")
    _loads_or_lightnet_error(parse_scene, doc, Path("."), "f.yaml")
    _loads_or_lightnet_error(parse_manifest, doc, "f.yaml")


@FUZZ
@given(mutated(scene_doc()))
def test_mutated_scenes_load_or_fail_cleanly(doc):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "scene.yaml"
        p.write_text(yaml.safe_dump(doc, allow_unicode=True))
        desc = _loads_or_lightnet_error(load_scene_file, p)
        if desc is not None:
            _loads_or_lightnet_error(Scene, desc, str(p))  # compiling checks areas, meshes


_SCENE = None


def _scene():
    global _SCENE
    if _SCENE is None:
        _SCENE = load_scene(EXAMPLES / "cornell-box" / "scene.yaml")
    return _SCENE


GI = yaml.safe_load(load_manifest("gi").source and Path(load_manifest("gi").source).read_text())


@FUZZ
@given(mutated(GI))
def test_mutated_manifests_load_or_fail_cleanly(doc):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "net.yaml"
        p.write_text(yaml.safe_dump(doc, allow_unicode=True))
        m = _loads_or_lightnet_error(load_manifest, p)
        if m is not None:
            # Building makes every operator (its cross-param checks) but sets nothing up.
            _loads_or_lightnet_error(check_memory, m, _scene())
            _loads_or_lightnet_error(build_network, m, _scene())
