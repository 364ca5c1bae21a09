"""Issue 21's materials through the scene readers (YAML, Mitsuba XML, OBJ/MTL), and the ops that
do not draw them refusing a scene that holds one, naming the op, the material and its kind."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.scene_docs import scene_doc, write_scene
from lightnet.errors import ValidationError
from lightnet.network import build_network, load_manifest
from lightnet.scene import Scene, load_scene, load_scene_file
from lightnet.scene.bsdfs import CONDUCTORS, kinds


def _doc_with(material: dict, width: int = 8) -> dict:
    doc = scene_doc(width=width)
    doc["materials"]["boxes"] = material
    for s in doc["shapes"]:
        if s["name"] in ("small-box", "large-box"):
            s["material"] = "boxes"
    return doc


def test_yaml_kinds_land_in_the_material_table(tmp_path):
    doc = _doc_with({"type": "roughconductor", "material": "au", "alpha": 0.3, "distribution": "ggx"})
    doc["materials"]["pl"] = {"type": "plastic", "diffuse_reflectance": [0.2, 0.3, 0.4], "ior": 1.6,
                              "nonlinear": True, "twosided": True}
    doc["materials"]["ph"] = {"type": "phong", "diffuse_reflectance": 0.3, "specular_reflectance": 0.6,
                              "exponent": 12}
    doc["materials"]["rg"] = {"type": "roughdielectric", "ior": 1.33, "alpha": 0.4}
    sc = load_scene(write_scene(tmp_path, doc))
    mats = sc.materials
    i = mats.index("boxes")
    assert mats.kind[i] == kinds.ROUGHCONDUCTOR
    np.testing.assert_allclose(mats.params[i, kinds.COLOR_B:kinds.COLOR_B + 3], CONDUCTORS["Au"][0])
    assert mats.params[i, kinds.ALPHA] == 0.3 and mats.params[i, kinds.DIST] == kinds.GGX
    j = mats.index("pl")
    assert mats.kind[j] == kinds.PLASTIC and mats.params[j, kinds.NONLINEAR] == 1 and mats.params[j, kinds.TWOSIDED] == 1
    assert mats.params[j, kinds.SPEC_WEIGHT] == pytest.approx(1 / (0.3 + 1))
    k = mats.index("ph")
    assert mats.kind[k] == kinds.PHONG and mats.params[k, kinds.EXPONENT] == 12
    r = mats.index("rg")
    assert mats.kind[r] == kinds.ROUGHDIELECTRIC and mats.params[r, kinds.ETA] == 1.33
    assert mats.params[r, kinds.DIST] == kinds.BECKMANN          # Mitsuba's default
    assert ("boxes", "roughconductor") in mats.library_kinds()
    assert mats.kind[mats.index("white")] == kinds.DIFFUSE      # the old kinds keep their codes


@pytest.mark.parametrize("material, where", [
    ({"type": "conductor", "material": "unobtainium"}, "materials.boxes.material: unknown conductor"),
    ({"type": "conductor", "material": "Au", "eta": 1.0}, "materials.boxes: give either material"),
    ({"type": "roughconductor", "alpha": 2.0}, "materials.boxes.alpha"),
    ({"type": "roughconductor", "distribution": "phong"}, "materials.boxes.distribution"),
    ({"type": "phong", "diffuse_reflectance": 0.6, "specular_reflectance": 0.6},
     "materials.boxes.specular_reflectance: diffuse_reflectance + specular_reflectance above 1"),
    ({"type": "plastic", "roughness": 0.1}, "materials.boxes"),
    ({"type": "plastic", "nonlinear": "yes"}, "materials.boxes.nonlinear"),
])
def test_yaml_errors_name_the_field(tmp_path, material, where):
    with pytest.raises(ValidationError, match=where.replace("(", r"\(").replace("+", r"\+")):
        load_scene_file(write_scene(tmp_path, _doc_with(material)))


@pytest.mark.parametrize("op, inputs", [("direct", ""), ("photonmap", ""), ("irradiance_gradients", "[d]")])
def test_ops_that_do_not_draw_a_kind_refuse_it_by_name(tmp_path, op, inputs):
    sc = load_scene(write_scene(tmp_path, _doc_with({"type": "plastic"})))
    m = tmp_path / "net.yaml"
    extra = "  d: {op: pathtrace}\n" if inputs else ""
    m.write_text(f"network: t\noutput: n\nnodes:\n{extra}  n: {{op: {op}" + (f", inputs: {inputs}" if inputs else "") + "}\n")
    with pytest.raises(ValidationError) as e:
        build_network(load_manifest(m), sc, seed=0)
    msg = str(e.value)
    assert f"{op} does not draw material 'boxes' of kind plastic" in msg, msg


def test_pathtrace_builds_and_renders_a_library_scene(tmp_path):
    from lightnet.render import Renderer, RenderSettings
    sc = load_scene(write_scene(tmp_path, _doc_with({"type": "roughconductor", "material": "Cu", "alpha": 0.2})))
    net = build_network(load_manifest("pathtrace"), sc, seed=0)
    net.setup()
    img = Renderer(sc, net, RenderSettings(spp=2, seed=0)).render().image
    assert np.isfinite(img).all() and img.mean() > 0


def _xml(tmp_path, body: str):
    p = tmp_path / "scene.xml"
    p.write_text(f"""<scene version="3.0.0">
  <sensor type="perspective"><float name="fov" value="40"/><film type="hdrfilm"><integer name="width" value="8"/>
  <integer name="height" value="8"/></film></sensor>
  <shape type="rectangle"><emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  {body}
</scene>""")
    return p


def test_mitsuba_xml_kinds(tmp_path):
    p = _xml(tmp_path, """
      <bsdf type="twosided" id="rc"><bsdf type="roughconductor"><string name="distribution" value="ggx"/>
        <float name="alpha" value="0.25"/><string name="material" value="Ag"/></bsdf></bsdf>
      <bsdf type="roughdielectric" id="rd"><float name="int_ior" value="1.5"/><float name="alpha" value="0.2"/></bsdf>
      <bsdf type="phong" id="ph"><float name="exponent" value="40"/></bsdf>
      <bsdf type="conductor" id="c"><rgb name="eta" value="0.2, 0.9, 1.1"/><rgb name="k" value="3.9, 2.4, 2.2"/>
        <float name="ext_eta" value="2"/></bsdf>
      <shape type="cube"><ref id="rc"/></shape><shape type="cube"><ref id="rd"/></shape>
      <shape type="cube"><ref id="ph"/></shape><shape type="cube"><ref id="c"/></shape>""")
    desc = load_scene_file(p)
    m = desc.materials
    assert m["rc"].type == "roughconductor" and m["rc"].twosided and m["rc"].alpha == 0.25
    assert m["rc"].distribution == "ggx"
    np.testing.assert_allclose(m["rc"].eta, CONDUCTORS["Ag"][0])
    assert m["rd"].type == "roughdielectric" and m["rd"].ior == pytest.approx(1.5 / 1.000277)
    assert m["ph"].type == "phong" and m["ph"].exponent == 40 and m["ph"].specular_reflectance.tolist() == [0.2] * 3
    np.testing.assert_allclose(m["c"].eta, [0.1, 0.45, 0.55])      # divided by ext_eta, as Mitsuba does
    assert not desc.warnings, desc.warnings                          # drawn as written: nothing to say
    Scene(desc)


@pytest.mark.parametrize("bsdf, said", [
    ('<bsdf type="roughconductor"><float name="alpha_u" value="0.1"/><float name="alpha_v" value="0.3"/></bsdf>',
     "anisotropic roughness"),
    ('<bsdf type="roughconductor"><string name="distribution" value="phong"/></bsdf>', "distribution 'phong'"),
    ('<bsdf type="conductor"><string name="material" value="Xx"/></bsdf>', "unknown conductor material 'Xx'"),
    ('<bsdf type="phong"><texture name="exponent" type="checkerboard"/></bsdf>', "a texture as exponent"),
])
def test_mitsuba_xml_unsupported_parameters_are_errors(tmp_path, bsdf, said):
    with pytest.raises(ValidationError, match=said):
        load_scene_file(_xml(tmp_path, f'<shape type="cube">{bsdf}</shape>'))


def test_mtl_ks_and_ns_make_phong_as_mitsubas_importer(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl shiny\nKd 0.6 0.5 0.4\nKs 0.6 0.6 0.6\nNs 25\nmap_bump b.png\n"
                                    "newmtl matte\nKd 0.5 0.5 0.5\nKs 0 0 0\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                                    "usemtl shiny\nf 1 2 3\nusemtl matte\nf 1 2 4\n")
    doc = scene_doc(width=8)
    doc["shapes"].append({"type": "mesh", "file": "m.obj"})
    sc = load_scene(write_scene(tmp_path, doc))
    mats = sc.materials
    shiny = next(i for i, n in enumerate(mats.names) if n.endswith("shiny"))
    matte = next(i for i, n in enumerate(mats.names) if n.endswith("matte"))
    assert mats.kind[shiny] == kinds.PHONG and mats.kind[matte] == kinds.DIFFUSE
    p = mats.params[shiny]
    assert p[kinds.EXPONENT] == 25
    # Kd + Ks = 1.2 in red: both scaled by 1/1.2 so the material conserves energy
    np.testing.assert_allclose(p[0:3], np.array([0.6, 0.5, 0.4]) / 1.2)
    np.testing.assert_allclose(p[3:6], np.full(3, 0.6) / 1.2)
    said = " ".join(sc.warnings) if hasattr(sc, "warnings") else ""
    assert "map_bump b.png not drawn" in said and "scaled down" in said, said


def test_pathtrace_point_light_at_a_library_surface_is_f_cos_over_r2(tmp_path):
    """max_depth 0: the request's own shadow rays only, so the result is exact: f cos I / r^2 from
    the BSDF kernel, at each request point, seen from its wo (the front or, two-sided, the back)."""
    from lightnet.lighting.bundle import RequestBundle
    from lightnet.lighting.facade import NodeContext
    from lightnet.lighting.registry import get_op
    from lightnet.scene import bsdfs
    doc = scene_doc(width=8)
    doc["shapes"] = [{"type": "rectangle", "material": "m", "to_world": [[5, 0, 0, 0], [0, 5, 0, 0], [0, 0, 1, 0],
                                                                          [0, 0, 0, 1]]}]
    doc["materials"] = {"m": {"type": "plastic", "diffuse_reflectance": [0.6, 0.3, 0.2], "ior": 1.5}}
    doc["emitters"] = [{"type": "point", "position": [0.3, -0.2, 1.5], "intensity": [2.0, 3.0, 4.0]}]
    sc = load_scene(write_scene(tmp_path, doc))
    rng = np.random.default_rng(5)
    n = 200
    p = np.c_[rng.uniform(-2, 2, (n, 2)), np.zeros(n)]
    wo = rng.normal(size=(n, 3))
    wo[:, 2] = np.abs(wo[:, 2]) + 0.1
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    normal = np.tile([0.0, 0.0, 1.0], (n, 1))
    op = get_op("pathtrace")(sc, {"max_depth": 0}, [], NodeContext("pt", seed=0))
    got = op.compute(RequestBundle(p, normal, wo, np.zeros(n, np.int32), np.arange(n, dtype=np.uint64)))
    # The expectation from the kernel at the float32 the node boundary rounds requests to.
    p32, wo32 = p.astype(np.float32).astype(np.float64), wo.astype(np.float32).astype(np.float64)
    to_l = np.array([0.3, -0.2, 1.5]) - p32
    r2 = np.einsum("ij,ij->i", to_l, to_l)
    wi = to_l / np.sqrt(r2)[:, None]
    row = sc.materials.params[0]
    # The rectangle's front normal is +z, the local frame's z; x and y do not matter to an isotropic BSDF.
    f = bsdfs.evaluate(bsdfs.CODES["plastic"], row, wi, wo32)
    expected = f * np.array([2.0, 3.0, 4.0]) / r2[:, None]
    assert expected.min() > 0
    np.testing.assert_allclose(got, expected, rtol=1e-5)
