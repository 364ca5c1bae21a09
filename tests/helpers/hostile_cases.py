"""Bad inputs for `lightnet render`: hostile files, runaway parameters, impossible outputs.

Shared by tests/test_hostile_inputs.py (each must exit 2 with a message naming the field or file)
and bench/hostile_inputs.py (which also measures time and memory of each as a real process).
Every case is (name, render arguments, environment overrides, text the error must contain).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .scene_docs import scene_doc


@dataclass
class Case:
    name: str
    args: list[str]                  # after `lightnet render`
    expect: str                      # the error message must contain this
    env: dict[str, str] = field(default_factory=dict)


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name).strip("-")


def _bomb(levels: int = 9) -> str:
    lines = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ",".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines)


def make_cases(tmp: Path) -> list[Case]:
    """Write every case's files under ``tmp`` and return the cases."""
    tmp.mkdir(parents=True, exist_ok=True)
    good_scene = tmp / "good.yaml"
    good_scene.write_text(yaml.safe_dump(scene_doc(width=8)))
    out = str(tmp / "out.exr")
    cases: list[Case] = []

    def scene_text(name: str, text: str | bytes, expect: str, suffix: str = ".yaml", **env) -> None:
        p = tmp / f"{_slug(name)}{suffix}"
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
        cases.append(Case(f"scene: {name}", [str(p), "-o", out], expect, env))

    def doc_case(name: str, edit, expect: str, **env) -> None:
        doc = scene_doc(width=8)
        edit(doc)
        scene_text(name, yaml.safe_dump(doc), expect, **env)

    def manifest_text(name: str, text: str | bytes, expect: str, **env) -> None:
        p = tmp / f"net-{_slug(name)}.yaml"
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
        cases.append(Case(f"manifest: {name}", [str(good_scene), "--network", str(p), "-o", out], expect, env))

    def node(name: str, op: str, params: dict, expect: str, inputs: list | None = None, **env) -> None:
        nodes = {"n": {"op": op, "params": params}}
        if inputs:
            nodes["n"]["inputs"] = inputs
            nodes.update({i: {"op": "direct"} for i in inputs})
        manifest_text(name, yaml.safe_dump({"output": "n", "nodes": nodes}), expect, **env)

    def args(name: str, extra: list[str], expect: str, **env) -> None:
        cases.append(Case(f"args: {name}", [str(good_scene)] + extra, expect, env))

    valid = yaml.safe_dump(scene_doc(width=8))
    # --- files (issue 8: alias bomb, size, encodings, nesting, integers, types) ---
    scene_text("alias bomb", _bomb() + "\n" + valid, "aliases are expanded")
    scene_text("recursive alias", "camera: &c [1, *c]\nshapes: []\n", "recursive")
    scene_text("5 MB of data", "camera: {fov: 40, width: 8, height: 8, junk: [" + "1234567, " * 600_000 + "]}\n",
               "limit (LIGHTNET_MAX_DOCUMENT_BYTES)")
    scene_text("under the size cap, 300k values", "camera: {junk: [" + "1, " * 300_000 + "]}\n",
               "LIGHTNET_MAX_DOCUMENT_VALUES")
    scene_text("non-UTF-8 (latin-1)", valid.replace("fov_axis: smaller", "fov_axis: sm\xe4ller").encode("latin-1"),
               "not UTF-8")
    scene_text("UTF-16 with BOM", valid.encode("utf-16"), "UTF-16")
    scene_text("UTF-16 without BOM", valid.encode("utf-16-le"), "NUL")
    scene_text("random bytes", bytes(range(256)) * 40, "not UTF-8")
    scene_text("deep nesting (flow)", "camera: " + "[" * 100_000 + "]" * 100_000 + "\n", "nesting")
    scene_text("deep nesting (block)", "camera:\n" + "".join(" " * i + "- \n" for i in range(1, 2000)), "nested")
    scene_text("deep nesting (JSON)", "[" * 100_000 + "]" * 100_000, "nested", suffix=".json")
    scene_text("5000-digit integer", valid.replace("width: 8", "width: " + "9" * 5000), "5000 digits")
    scene_text("5000-digit integer (JSON)",
               json.dumps(scene_doc(width=8)).replace('"width": 8', '"width": ' + "9" * 5000), "5000 digits",
               suffix=".json")
    scene_text("duplicate key", valid + "camera: {fov: 10}\n", "duplicate key 'camera'")
    scene_text("duplicate key (JSON)", '{"camera": {}, "camera": {}}', "duplicate key 'camera'", suffix=".json")
    scene_text("python tag", "camera: !!python/object/apply:os.system [echo hi]\n", "constructor")
    scene_text("invalid YAML", "camera: {fov: 40\nshapes: [\n", "not valid YAML")
    scene_text("empty file", "", "must be a mapping")
    scene_text("NUL character", valid + "\x00", "NUL")
    doc_case("fov_axis: [x]", lambda d: d["camera"].update(fov_axis=["x"]), "camera.fov_axis")
    doc_case("material type: [x]", lambda d: d["materials"]["white"].update(type=["x"]), "materials.white.type")
    doc_case("shape type: {a: b}", lambda d: d["shapes"][1].update(type={"a": "b"}), "shapes[1].type")
    doc_case("huge string value", lambda d: d["camera"].update(fov_axis="x" * 1_000_000), "camera.fov_axis")
    doc_case("1000 unknown keys", lambda d: d["camera"].update({f"k{i}": i for i in range(1000)}), "more problems")
    doc_case("width 100000", lambda d: d["camera"].update(width=100_000), "camera.width")
    doc_case("coordinate 1e300", lambda d: d["shapes"][1]["to_world"][0].__setitem__(3, 1e300), "magnitude")
    doc_case("shape name a list", lambda d: d["shapes"][1].update(name=[1, 2]), "shapes[1].name")
    doc_case("mesh path with NUL", lambda d: d["shapes"].append({"type": "mesh", "file": "a\0.ply"}), "NUL")
    doc_case("zero-area emitter (sphere)", lambda d: d["shapes"].__setitem__(0, {
        "type": "sphere", "radius": 1e-200, "emitter": {"type": "area", "radiance": 10}}), "shapes[0].emitter")
    doc_case("zero-area emitter (flattened rectangle)", lambda d: d["shapes"][0].update(to_world=[
        [1e-7, 0, 0, 0], [0, 1e-7, 0, 0.5], [0, 0, 1e12, 0], [0, 0, 0, 1]]), "shapes[0].emitter")
    mesh_dir = tmp / "mesh"
    mesh_dir.mkdir(exist_ok=True)
    (mesh_dir / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n" * 10)
    (mesh_dir / "line.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")  # one degenerate triangle
    mesh_doc = scene_doc(width=8)
    mesh_doc["shapes"].append({"type": "mesh", "file": "tri.obj"})
    (mesh_dir / "scene.yaml").write_text(yaml.safe_dump(mesh_doc))
    mesh_doc["shapes"][-1] = {"type": "mesh", "file": "line.obj", "emitter": {"type": "area", "radiance": 5}}
    (mesh_dir / "line-emitter.yaml").write_text(yaml.safe_dump(mesh_doc))
    cases.append(Case("scene: zero-area emitter (degenerate mesh)", [str(mesh_dir / "line-emitter.yaml"), "-o", out],
                      "shapes[8].emitter"))
    cases.append(Case("scene: mesh above LIGHTNET_MAX_MESH_BYTES", [str(mesh_dir / "scene.yaml"), "-o", out],
                      "LIGHTNET_MAX_MESH_BYTES", {"LIGHTNET_MAX_MESH_BYTES": "100"}))
    corrupt = {"index past the vertices.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 999999\n",
               "negative index past the start.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -9\n",
               "NaN vertex.obj": "v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
               "10^12 vertices claimed.ply": "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\n"
               "property float x\nproperty float y\nproperty float z\nend_header\n\0\0",
               "random bytes.ply": bytes(range(256)) * 8}
    for label, data in corrupt.items():
        f = mesh_dir / _slug(label)
        f = f.with_name(f.name[:-4] + label[-4:])
        f.write_bytes(data if isinstance(data, bytes) else data.encode())
        mesh_doc["shapes"][-1] = {"type": "mesh", "file": f.name}
        (mesh_dir / f"{f.stem}.yaml").write_text(yaml.safe_dump(mesh_doc))
        cases.append(Case(f"mesh: {label}", [str(mesh_dir / f"{f.stem}.yaml"), "-o", out], "shapes[8].file"))
    cases.append(Case("scene: a directory", [str(tmp), "-o", out], "cannot read scene file"))
    cases.append(Case("scene: /dev/zero", ["/dev/zero", "-o", out], "not a regular file"))
    cases.append(Case("scene: bad LIGHTNET_MAX_DOCUMENT_BYTES", [str(good_scene), "-o", out],
                      "LIGHTNET_MAX_DOCUMENT_BYTES", {"LIGHTNET_MAX_DOCUMENT_BYTES": "lots"}))
    # --- manifests ---
    manifest_text("alias bomb", _bomb() + "\noutput: n\nnodes: {n: {op: direct}}\n", "aliases are expanded")
    manifest_text("5 MB", "output: n\nnodes: {n: {op: direct}}\njunk: '" + "x" * 5_000_000 + "'\n", "limit")
    manifest_text("UTF-16", "output: n\nnodes: {n: {op: direct}}\n".encode("utf-16"), "UTF-16")
    manifest_text("output: 1", "output: 1\nnodes:\n  1: {op: direct}\n", "output: expected a node name")
    manifest_text("duplicate node", "output: n\nnodes:\n  n: {op: direct}\n  n: {op: pathtrace}\n", "duplicate key 'n'")
    manifest_text("5000-digit photons", "output: n\nnodes: {n: {op: photonmap, params: {photons: "
                  + "9" * 5000 + "}}}\n", "5000 digits")
    manifest_text("placement: [x]", "output: n\nnodes: {n: {op: direct, placement: [x]}}\n", "nodes.n.placement")
    manifest_text("seed 2^64", "seed: 18446744073709551616\noutput: n\nnodes: {n: {op: direct}}\n", "seed")
    manifest_text("200 nodes", yaml.safe_dump({"output": "n0", "nodes": {f"n{i}": {"op": "combine", "inputs": [f"n{i + 1}"]}
                                                                         for i in range(199)} | {"n199": {"op": "direct"}}}),
                  "at most 128")
    node("photons: 1e12", "photonmap", {"photons": 10 ** 12}, "nodes.n.params.photons")
    node("photons: 4e9 (memory)", "photonmap", {"photons": 4_000_000_000}, "nodes.n.params.photons",
         LIGHTNET_MAX_MEMORY="16G")
    node("chunk_size: 1e9", "photonmap", {"chunk_size": 10 ** 9}, "nodes.n.params.chunk_size")
    node("k: 10000 (memory)", "photonmap", {"k": 10_000}, "nodes.n.params.k", LIGHTNET_MAX_MEMORY="1G")
    node("light_samples: 1000000", "pathtrace", {"light_samples": 1_000_000}, "nodes.n.params.light_samples")
    node("light_samples: 1024 (memory)", "pathtrace", {"light_samples": 1024}, "nodes.n.params.light_samples",
         LIGHTNET_MAX_MEMORY="1G")
    node("max_depth: 100000", "pathtrace", {"max_depth": 100_000}, "nodes.n.params.max_depth")
    node("samples: 1e6", "direct", {"samples": 1_000_000}, "nodes.n.params.samples")
    node("M: 100000", "irradiance_gradients", {"M": 100_000}, "nodes.n.params.M", inputs=["d"])
    node("batch_rays: 1e12", "irradiance_gradients", {"batch_rays": 10 ** 12}, "nodes.n.params.batch_rays",
         inputs=["d"])
    node("weights: [.nan]", "combine", {"weights": [float("nan")]}, "nodes.n.params.weights", inputs=["d"])
    node("weights: [1e300]", "combine", {"weights": [1e300]}, "nodes.n.params.weights", inputs=["d"])
    node("photons: 'lots'", "photonmap", {"photons": "lots"}, "nodes.n.params.photons")
    # --- arguments and outputs ---
    args("--exposure nan", ["--exposure", "nan", "-o", str(tmp / "x.png")], "--exposure")
    args("--exposure inf", ["--exposure", "inf", "-o", str(tmp / "x.png")], "--exposure")
    args("--spp 1e9", ["--spp", "1000000000", "-o", out], "--spp")
    args("--threads 100000", ["--threads", "100000", "-o", out], "--threads")
    args("--seed -1", ["--seed", "-1", "-o", out], "--seed")
    (tmp / "a-directory.exr").mkdir(exist_ok=True)
    args("output is a directory", ["-o", str(tmp / "a-directory.exr")], "is a directory")
    args("output extension .jpg", ["-o", str(tmp / "x.jpg")], "unknown image format")
    args("output without extension", ["-o", str(tmp / "x")], "unknown image format")
    args("output folder not writable", ["-o", "/proc/lightnet-out.exr"], "not writable")
    (tmp / "a-file").write_text("x")
    args("output folder is a file", ["-o", str(tmp / "a-file" / "x.exr")], "cannot create the output folder")
    huge = scene_doc(width=16384)  # the largest image the format allows: 6 GiB of float64 RGB alone
    (tmp / "huge-image.yaml").write_text(yaml.safe_dump(huge))
    cases.append(Case("args: 16384x16384 image (memory)", [str(tmp / "huge-image.yaml"), "-o", out],
                      "camera.width x height (the image)", {"LIGHTNET_MAX_MEMORY": "2G"}))
    return cases
