"""Shading normals (scene/normals.py): corner normals from OBJ vn, PLY normals and Mitsuba's smooth
default, transformed by the inverse transpose and flipped with flip_normals; drawn by pathtrace
and direct with the shading normal's cosines and the geometric surface's guards; a smooth
low-poly sphere compared with Mitsuba 3 (scalar_rgb) at equal spp, which face normals fail."""

from __future__ import annotations

import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lightnet
from lightnet.lighting.direct import Direct
from lightnet.lighting.facade import NodeContext
from lightnet.lighting.registry import get_op
from lightnet.lighting.pathtrace import PathTrace
from lightnet.scene.normals import shading_normals_at, smooth_vertex_normals, transform_corner_normals
from lightnet.scene.scene import load_scene


def icosphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere: (V,3) vertices on the sphere and (T,3) outward-wound faces."""
    t = (1 + 5 ** 0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(x, float) / np.linalg.norm(x) for x in v]
    for _ in range(subdivisions):
        cache: dict = {}
        out = []

        def mid(a, b):
            k = (min(a, b), max(a, b))
            if k not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[k] = len(verts) - 1
            return cache[k]
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            out += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        f = out
    return np.array(verts), np.array(f)


def write_obj(path: Path, with_vn: bool) -> None:
    v, f = icosphere(1)
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in v]
    if with_vn:
        lines += [f"vn {x:.9f} {y:.9f} {z:.9f}" for x, y, z in v]
        lines += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in f]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


YAML = """\
camera: {{look_at: {{origin: [0, 0, 4], target: [0, 0, 0], up: [0, 1, 0]}}, fov: 40, width: {w}, height: {w}}}
materials:
  w: {{type: diffuse, reflectance: [0.7, 0.7, 0.7]}}
shapes:
  - {{type: mesh, file: {obj}, material: w{extra}}}
  - {{type: rectangle, to_world: [[1,0,0,0],[0,0,-1,3],[0,1,0,0],[0,0,0,1]], emitter: {{radiance: [20, 20, 20]}}}}
"""
XML = """\
<scene version="3.0.0">
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{w}"/>
      <rfilter type="box"/></film>
    <sampler type="independent"><integer name="sample_count" value="{spp}"/></sampler>
  </sensor>
  <bsdf type="diffuse" id="w"><rgb name="reflectance" value="0.7, 0.7, 0.7"/></bsdf>
  <shape type="obj"><string name="filename" value="{obj}"/>{extra}<ref id="w"/></shape>
  <shape type="rectangle"><transform name="to_world"><matrix value="1 0 0 0  0 0 -1 3  0 1 0 0  0 0 0 1"/>
    </transform><emitter type="area"><rgb name="radiance" value="20, 20, 20"/></emitter></shape>
</scene>
"""


def sphere_scene(folder: Path, width: int = 32, spp: int = 64, with_vn: bool = True,
                 yaml_extra: str = "", xml_extra: str = "") -> tuple[Path, Path]:
    obj = "ico.obj" if with_vn else "ico_flat.obj"
    write_obj(folder / obj, with_vn)
    yml = folder / f"scene{yaml_extra and '_x'}.yaml"
    yml.write_text(YAML.format(w=width, obj=obj, extra=yaml_extra))
    xml = folder / f"scene{xml_extra and '_x'}.xml"
    xml.write_text(XML.format(w=width, spp=spp, obj=obj, extra=xml_extra))
    return yml, xml


_MITSUBA = r"""
import sys
import numpy as np
import mitsuba as mi
mi.set_variant("scalar_rgb")
scene = mi.load_file(sys.argv[1])
img = np.array(mi.render(scene, spp=int(sys.argv[2]), seed=int(sys.argv[3]),
                        integrator=mi.load_dict({"type": "path", "max_depth": -1})))
np.save(sys.argv[4], img[..., :3].astype(np.float64))
"""


def mitsuba_image(xml: Path, spp: int, seed: int, out: Path) -> np.ndarray:
    res = subprocess.run([sys.executable, "-c", _MITSUBA, str(xml), str(spp), str(seed), str(out)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return np.load(out)


# --- the scene: where the corner normals come from ---------------------------------------------

def test_obj_vn_become_corner_normals_on_the_viewer_side(tmp_path):
    yml, _ = sphere_scene(tmp_path)
    sc = load_scene(yml)
    assert sc.has_shading_normals and sc.tri_shading.dtype == np.float32
    v, f = icosphere(1)
    sphere_rows = sc.tri_shape == 0
    # the sphere's corners are the file's vn (unit positions); the rectangle's its face normal
    assert np.allclose(sc.tri_shading[sphere_rows], v[f], atol=1e-6)
    rect = sc.tri_shading[~sphere_rows]
    assert np.allclose(rect, sc.tri_normal[~sphere_rows][:, None, :], atol=1e-6)
    # at a hit: the blend of the corners, normalised, which on a sphere is close to the position
    tri = np.arange(80)
    centroid = sc.triangles[tri].mean(axis=1)
    ns = sc.shading_normals_at(tri, centroid, sc.tri_normal[tri])
    assert np.allclose(np.linalg.norm(ns, axis=1), 1.0)
    assert np.allclose(ns, centroid / np.linalg.norm(centroid, axis=1)[:, None], atol=1e-6)
    # flipped to the side of the given (geometric) normal: seen from inside, it points inward
    assert np.allclose(sc.shading_normals_at(tri, centroid, -sc.tri_normal[tri]), -ns)
    # and the face normals differ from it at a corner of the face (the faceting this removes)
    corner = sc.triangles[tri, 0] * 0.999 + centroid * 0.001
    nc = sc.shading_normals_at(tri, corner, sc.tri_normal[tri])
    assert np.degrees(np.arccos(np.clip((nc * sc.tri_normal[tri]).sum(1), -1, 1))).max() > 10


def test_face_normals_true_and_a_yaml_obj_without_vn_shade_flat(tmp_path):
    yml, _ = sphere_scene(tmp_path, yaml_extra=", face_normals: true")
    assert not load_scene(yml).has_shading_normals
    yml, _ = sphere_scene(tmp_path, with_vn=False)
    sc = load_scene(yml)
    assert not sc.has_shading_normals   # the scene YAML keeps face normals for a mesh without vn
    assert "shading_normal" not in PathTrace.reads_for(sc) and "shading_normal" not in Direct.reads_for(sc)
    assert "wo" not in PathTrace.reads_for(sc)   # the wire of a flat diffuse scene is as before


def test_mitsuba_default_smooths_an_obj_without_vn_as_mitsuba_does(tmp_path):
    pytest.importorskip("mitsuba")
    _, xml = sphere_scene(tmp_path, with_vn=False)
    sc = load_scene(xml)
    assert sc.has_shading_normals
    assert "shading_normal" in PathTrace.reads_for(sc) and "shading_normal" in Direct.reads_for(sc)
    _, flat = sphere_scene(tmp_path, with_vn=False, xml_extra='<boolean name="face_normals" value="true"/>')
    assert not load_scene(flat).has_shading_normals
    # Mitsuba 3's own vertex normals of the same OBJ (recompute_vertex_normals: angle-weighted)
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    mesh = mi.load_dict({"type": "obj", "filename": str(tmp_path / "ico_flat.obj")})
    mv = np.array(mesh.vertex_positions_buffer()).reshape(-1, 3)
    mn = np.array(mesh.vertex_normals_buffer()).reshape(-1, 3)
    mf = np.array(mesh.faces_buffer()).reshape(-1, 3)
    ours = smooth_vertex_normals(mv, mf)
    assert np.abs(ours - mn).max() < 1e-5
    # and the scene's corners are those (Mitsuba keeps the OBJ's positions as they are)
    sphere = sc.tri_shading[sc.tri_shape == 0]
    assert np.abs(sphere - mn[mf]).max() < 1e-5


def test_to_world_transforms_by_the_inverse_transpose_and_flip_normals_flips(tmp_path):
    m = np.diag([2.0, 1.0, 0.5, 1.0])
    m[:3, 3] = (0.3, 0, 0)
    n = np.array([[[1.0, 1.0, 0.0], [0, 0, 1.0], [0, 1.0, 0]]]) / np.array([[[2 ** 0.5], [1], [1]]])
    w = transform_corner_normals(n, m)
    want = n @ np.linalg.inv(m[:3, :3])         # row vectors times M^-1 = (M^-T n)^T
    want /= np.linalg.norm(want, axis=2, keepdims=True)
    assert np.allclose(w, want)
    # a tangent of the surface, mapped by M, stays perpendicular to the mapped normal
    tangent = np.array([1.0, -1.0, 0.0])
    assert abs((m[:3, :3] @ tangent) @ w[0, 0]) < 1e-12
    assert np.allclose(transform_corner_normals(n, m, flip=True), -w[:, [0, 2, 1]])
    # in a scene: a flipped, squashed sphere's corner normals point inward and follow the winding
    yml, _ = sphere_scene(tmp_path, yaml_extra=", flip_normals: true, to_world: [[1,0,0,0],[0,0.5,0,0],[0,0,1,0],[0,0,0,1]]")
    sc = load_scene(yml)
    rows = sc.tri_shape == 0
    assert (np.einsum("tcj,tj->tc", sc.tri_shading[rows], sc.tri_normal[rows]) > 0).all()   # same side as ng
    assert ((sc.tri_shading[rows] * sc.triangles[rows]).sum(axis=2) < 0).all()               # inward


def test_ply_vertex_normals_are_read(tmp_path):
    v, f = icosphere(1)
    nrm = v * np.array([1.0, 1.0, 1.0])
    head = ("ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\n"
            "property float nx\nproperty float ny\nproperty float nz\nelement face %d\n"
            "property list uchar int vertex_indices\nend_header\n" % (len(v), len(f)))
    body = "".join("%.9f %.9f %.9f %.9f %.9f %.9f\n" % (*p, *q) for p, q in zip(v, nrm))
    body += "".join("3 %d %d %d\n" % tuple(x) for x in f)
    (tmp_path / "ico.ply").write_text(head + body)
    yml, _ = sphere_scene(tmp_path)
    (tmp_path / "ply.yaml").write_text(yml.read_text().replace("ico.obj", "ico.ply"))
    sc = load_scene(tmp_path / "ply.yaml")
    assert sc.has_shading_normals
    assert np.allclose(sc.tri_shading[sc.tri_shape == 0], v[f], atol=1e-6)


def test_shading_normals_at_a_sphere_or_a_degenerate_blend_is_the_side():
    tris = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=np.float64)
    corners = np.array([[[0, 0, 1], [0, 0, -1], [0, 0, 1]]], dtype=np.float32)
    side = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    out = shading_normals_at(tris, corners, np.array([-1, 0]), np.array([[0, 0, 0], [0.5, 0, 0]]), side)
    assert np.array_equal(out, side)   # a sphere row, and a blend of opposite corners (zero length)


# --- drawing: pathtrace and direct against Mitsuba 3 -------------------------------------------

def test_pathtrace_shades_a_smooth_sphere_as_mitsuba_and_face_normals_fail(tmp_path):
    pytest.importorskip("mitsuba")
    spp = 64
    yml, xml = sphere_scene(tmp_path, spp=spp)
    ref = mitsuba_image(xml, spp, 0, tmp_path / "mi0.npy")
    ref1 = mitsuba_image(xml, spp, 1, tmp_path / "mi1.npy")
    own = np.sqrt(((ref1 - ref) ** 2).mean())
    img = lightnet.render(str(yml), network="pathtrace", spp=spp)
    m_ref, m_img = ref.mean(), img.mean()
    assert abs(m_img / m_ref - 1) < 0.01, (m_img, m_ref)
    rmse = np.sqrt(((img - ref) ** 2).mean())
    assert rmse <= 1.1 * own, (rmse, own)
    # the same sphere with face normals: its facets are the test's to catch
    flat_yml, _ = sphere_scene(tmp_path, spp=spp, yaml_extra=", face_normals: true")
    flat = lightnet.render(str(flat_yml), network="pathtrace", spp=spp)
    rmse_flat = np.sqrt(((flat - ref) ** 2).mean())
    assert rmse_flat > 1.1 * own, (rmse_flat, own)
    # direct is pathtrace here (a lone convex sphere: no light returns to it)
    d = lightnet.render(str(yml), network="direct", spp=spp)
    assert abs(d.mean() / m_ref - 1) < 0.01
    assert np.sqrt(((d - ref) ** 2).mean()) <= 1.1 * own


def test_no_light_leaks_through_the_geometric_surface(tmp_path):
    """A quad whose vertex normals lean 60 degrees toward a light behind its geometric surface
    receives nothing from it, though the shading cosine is positive there."""
    tilt = np.array([0.0, np.sin(np.radians(60)), np.cos(np.radians(60))])
    quad = ("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n" + "vn %.9f %.9f %.9f\n" % tuple(tilt)
            + "f 1//1 2//1 3//1\nf 1//1 3//1 4//1\n")
    (tmp_path / "quad.obj").write_text(quad)
    # the light below the quad's plane (z in [-2.2, -0.2], at y = 3, facing -y): every direction to it
    # is below the geometric surface and above the tilted shading one. The points sit just past the
    # quad's edge (y = 1.001), so a shadow ray toward the light does not hit the quad: only the guard
    # keeps the light out.
    doc = """\
camera: {look_at: {origin: [0, 0, 3], target: [0, 0, 0], up: [0, 1, 0]}, fov: 40, width: 8, height: 8}
materials:
  w: {type: diffuse, reflectance: [0.8, 0.8, 0.8], twosided: false}
shapes:
  - {type: mesh, file: quad.obj, material: w}
  - {type: rectangle, to_world: [[3,0,0,0],[0,0,-1,3],[0,1,0,-1.2],[0,0,0,1]], emitter: {radiance: [10, 10, 10]}}
"""
    (tmp_path / "leak.yaml").write_text(doc)
    sc = load_scene(tmp_path / "leak.yaml")
    assert sc.has_shading_normals
    # requests on the quad's front, their shading normals leaning toward the light
    from lightnet.lighting.bundle import RequestBundle
    from lightnet.lighting.light_sampling import direct_irradiance
    n = 64
    p = np.column_stack([np.linspace(-0.5, 0.5, n), np.full(n, 1.001), np.zeros(n)])
    ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    ns = sc.shading_normals_at(np.zeros(n, dtype=np.int32), p, ng)
    assert np.allclose(ns, tilt, atol=1e-6)
    e = direct_irradiance(sc, p, ng, np.uint64(7), np.arange(n, dtype=np.uint64), 16, ns)
    assert np.array_equal(e, np.zeros_like(e))
    # the guard is what stops it: shading with the tilted normal alone (as if it were geometric), the
    # same shadow rays reach the light
    e_leak = direct_irradiance(sc, p, ns, np.uint64(7), np.arange(n, dtype=np.uint64), 16)
    assert e_leak.min() > 0
    # pathtrace draws none of it either
    b = RequestBundle(p, ng, np.tile([0.0, 0.0, 1.0], (n, 1)), np.zeros(n, dtype=np.int32),
                      np.arange(n, dtype=np.uint64), None, ns)
    op = get_op("pathtrace")(sc, {"max_depth": 3}, [], NodeContext("pt", seed=0))
    assert np.array_equal(op.compute(b), np.zeros((n, 3)))


def test_ops_that_keep_face_normals_say_so_once_per_node(tmp_path, caplog):
    yml, _ = sphere_scene(tmp_path, width=8)
    with caplog.at_level(logging.WARNING, logger="lightnet.lighting"):
        lightnet.render(str(yml), network="photon-gi", spp=2)
    said = [r.getMessage() for r in caplog.records if "face normals" in r.getMessage()]
    assert len(said) == 1 and "photonmap 'global'" in said[0], said   # the caustic map is empty: not said
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lightnet.lighting"):
        lightnet.render(str(yml), network="gi", spp=2)
    said = [r.getMessage() for r in caplog.records if "face normals" in r.getMessage()]
    assert sum("irradiance_gradients" in s for s in said) == 1, said
    # a flat scene says none of it
    flat, _ = sphere_scene(tmp_path, width=8, yaml_extra=", face_normals: true")
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lightnet.lighting"):
        lightnet.render(str(flat), network="gi", spp=2)
    assert not [r for r in caplog.records if "face normals" in r.getMessage()]


def test_a_smooth_mirror_is_said_to_reflect_about_its_face_normals(tmp_path, caplog):
    yml, _ = sphere_scene(tmp_path, width=8)
    doc = yml.read_text().replace("w: {type: diffuse, reflectance: [0.7, 0.7, 0.7]}",
                                  "w: {type: mirror, reflectance: [0.9, 0.9, 0.9]}")
    (tmp_path / "mirror.yaml").write_text(doc)
    with caplog.at_level(logging.WARNING, logger="lightnet.scene"):
        sc = load_scene(tmp_path / "mirror.yaml")
    said = [w for w in sc.warnings if "shading normals" in w]
    assert len(said) == 1 and "'mesh0'" in said[0] and "face normals" in said[0], sc.warnings


def _write_serialized_with_normals(path: Path, v: np.ndarray, n: np.ndarray, f: np.ndarray) -> None:
    """Mitsuba's .serialized container (version 4, single precision, flag 0x1: vertex normals),
    written independently of the reader: positions, then normals, then the index triples."""
    import struct
    import zlib
    body = struct.pack("<I", 0x1000 | 0x1) + b"ico\0" + struct.pack("<QQ", len(v), len(f))
    body += v.astype("<f4").tobytes() + n.astype("<f4").tobytes() + f.astype("<u4").tobytes()
    blob = struct.pack("<HH", 0x041C, 4) + zlib.compress(body)
    path.write_bytes(blob + np.array([0], dtype="<u8").tobytes() + struct.pack("<I", 1))


def test_serialized_normals_are_read_as_mitsuba_reads_them(tmp_path):
    v, f = icosphere(1)
    n = v + 0.3 * np.array([1.0, 0.0, 0.0])          # not the smooth normals: the file's must win
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    _write_serialized_with_normals(tmp_path / "ico.serialized", v, n, f)
    yml, _ = sphere_scene(tmp_path)
    (tmp_path / "ser.yaml").write_text(yml.read_text().replace("ico.obj", "ico.serialized"))
    sc = load_scene(tmp_path / "ser.yaml")
    assert sc.has_shading_normals
    assert np.abs(sc.tri_shading[sc.tri_shape == 0] - n[f]).max() < 1e-6
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    mesh = mi.load_dict({"type": "serialized", "filename": str(tmp_path / "ico.serialized")})
    mn = np.array(mesh.vertex_normals_buffer()).reshape(-1, 3)
    mf = np.array(mesh.faces_buffer()).reshape(-1, 3)
    assert np.abs(sc.tri_shading[sc.tri_shape == 0] - mn[mf]).max() < 1e-6


def test_an_obj_with_vn_on_some_faces_only_shades_flat_and_says_so(tmp_path):
    (tmp_path / "part.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\n"
                                       "f 1//1 2//1 3//1\nf 2 4 3\n")
    yml, _ = sphere_scene(tmp_path)
    (tmp_path / "part.yaml").write_text(yml.read_text().replace("ico.obj", "part.obj"))
    sc = load_scene(tmp_path / "part.yaml")
    assert not sc.has_shading_normals
    assert any("part.obj: vertex normals (vn) missing on some faces" in w for w in sc.warnings), sc.warnings


def test_smooth_normals_split_at_a_uv_seam_as_mitsuba_does(tmp_path):
    """Mitsuba's OBJ reader keys a vertex by its position and uv indices, so the corner at a uv
    seam gets one smooth normal per side; lightnet's computed corners equal Mitsuba 3's."""
    mi = pytest.importorskip("mitsuba")
    (tmp_path / "seam.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0.5\nv 0 1 0\nv 2 0 0.3\n"
                                       "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\n"
                                       "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 2/5 5/2 3/3\n")
    mi.set_variant("scalar_rgb")
    mesh = mi.load_dict({"type": "obj", "filename": str(tmp_path / "seam.obj")})
    assert mesh.vertex_count() == 6     # v 2 split: two uvs
    mn = np.array(mesh.vertex_normals_buffer()).reshape(-1, 3)
    mf = np.array(mesh.faces_buffer()).reshape(-1, 3)
    from lightnet.scene.meshes import load_mesh
    ours = load_mesh(tmp_path / "seam.obj", normals="smooth").tri_normals
    assert np.abs(ours - mn[mf]).max() < 1e-6
    # without the split (positions only) the seam's corner would differ: the test can tell
    from lightnet.scene.obj_loader import read_obj
    from lightnet.scene.normals import smooth_corner_normals
    o = read_obj(tmp_path / "seam.obj")
    assert np.abs(smooth_corner_normals(o.vertices, o.faces) - mn[mf]).max() > 1e-3
