"""The scene store carries every file a scene reads, not only its meshes: an OBJ's MTL decides
the materials, and a worker without it would draw the mesh grey (a plausible wrong picture)."""

from __future__ import annotations

import yaml

from lightnet.jobs.limits import Limits
from lightnet.jobs.intake import intake, stored_files
from lightnet.scene.dependencies import scene_files

from helpers.cluster import cluster, embedded, manifest, max_rel_diff, settings
from helpers.scene_docs import scene_file

OBJ = "mtllib tri.mtl\nv -0.5 0.2 -0.3\nv 0.5 0.2 -0.3\nv 0 0.9 -0.3\nusemtl red\nf 1 2 3\n"
MTL = "newmtl red\nKd 0.9 0.05 0.05\n"


def _scene_with_mtl(tmp_path):
    path = scene_file(tmp_path, 24)
    doc = yaml.safe_load(path.read_text())
    doc["shapes"].append({"type": "mesh", "file": "tri.obj", "name": "tri"})  # materials from its MTL
    path.write_text(yaml.safe_dump(doc))
    (tmp_path / "tri.obj").write_text(OBJ)
    (tmp_path / "tri.mtl").write_text(MTL)
    return path


def test_the_store_and_the_upload_carry_the_mtl(tmp_path, redis_server):
    path = _scene_with_mtl(tmp_path)
    files = scene_files(path)
    assert set(files) == {"scene.yaml", "tri.obj", "tri.mtl"}
    info = intake(redis_server.client(), files, "scene.yaml", Limits())
    main, stored = stored_files(redis_server.client(), info["id"])
    assert main == "scene.yaml" and stored["tri.mtl"] == MTL.encode()


def test_an_obj_with_mtl_materials_renders_the_same_on_the_cluster(tmp_path, pool, redis_server):
    path = _scene_with_mtl(tmp_path)
    m = manifest("mtlscene", {"direct": {"op": "direct", "params": {"samples": 2}, "placement": "cluster"}},
                 "direct")
    st = settings()
    want = embedded(path, m, st)
    got, _ = cluster(redis_server.url, path, m, st)
    assert max_rel_diff(got.image, want) <= 1e-5
    red = want[..., 0] > 2 * want[..., 1] + 1e-3   # the red triangle is in the picture
    assert red.sum() > 10
