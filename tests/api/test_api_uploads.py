"""Uploads and submissions the API must refuse with a clear 4xx instead of a 500, a silent
replacement or a job that fails later: unsafe or clashing file names, chunked bodies over the upload
limit, scene documents over ``max_scene_bytes``, meshes that crash the loader, a network that cannot
fit in memory, a malformed worker stats entry. A real redis-server and a real uvicorn coordinator."""

from __future__ import annotations

import json

import msgpack
import pytest
import yaml

from helpers.coordinator import Coordinator
from helpers.scene_docs import scene_doc

DOC_BYTES = 64 << 10
LIMITS = {"max_upload_bytes": 200_000, "max_meshes": 4, "max_width": 128, "max_height": 128}
TRI = b"v -0.3 -1 -0.3\nv 0.3 -1 -0.3\nv 0 -0.4 0\nf 1 2 3\n"


@pytest.fixture(scope="module")
def coord(redis_server, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("coord-up"), concurrency=0,
                     env={"LIGHTNET_LIMITS": json.dumps(LIMITS), "LIGHTNET_MAX_DOCUMENT_BYTES": str(DOC_BYTES)}) as c:
        yield c


def _scene(*meshes: str, width: int = 32) -> bytes:
    doc = scene_doc(width=width)
    doc["shapes"] += [{"type": "mesh", "file": m, "material": "white"} for m in meshes]
    return yaml.safe_dump(doc).encode()


def _upload(http, scene: bytes, parts: list[tuple[str, bytes]], scene_name: str = "scene.yaml"):
    return http.post("/v1/scenes", files=[("scene", (scene_name, scene))] + [("files", p) for p in parts])


def _paths(r) -> list[str]:
    return [p["path"] for p in r.json()["problems"]]


@pytest.mark.parametrize("parts, bad", [
    ([(".", TRI)], "scene.files['.']"),
    ([("a", TRI), ("a/b", TRI)], "scene.files['a']"),            # a file and a folder of the same name
    ([("m/./t.obj", TRI)], "scene.files['m/./t.obj']"),
    ([("m//t.obj", TRI)], "scene.files['m//t.obj']"),
    ([("m\\t.obj", TRI)], "scene.files['m\\\\t.obj']"),
    ([(".complete", TRI)], "scene.files['.complete']"),
    ([("x" * 256 + ".obj", TRI)], None),
])
def test_unsafe_or_clashing_part_names_are_422_naming_the_part(http, parts, bad):
    r = _upload(http, _scene(parts[-1][0]), parts)
    assert r.status_code == 422, r.text[:400]
    assert r.json()["error"] == "validation"
    if bad is not None:
        assert bad in _paths(r), r.json()
    else:
        assert any(p.startswith("scene.files[") for p in _paths(r)), r.json()
        assert "255" in r.text


def test_a_part_twice_or_with_the_scenes_name_is_422_not_a_silent_replacement(http):
    r = _upload(http, _scene("t.obj"), [("t.obj", TRI), ("t.obj", b"v 0 0 0\n")])
    assert r.status_code == 422 and "scene.files['t.obj']" in _paths(r), r.text[:400]
    assert "twice" in r.text
    r = _upload(http, _scene("my t.obj"), [("my t.obj", TRI), ("my t.obj", TRI)])  # a space in the name
    assert r.status_code == 422 and "scene.files['my t.obj']" in _paths(r), r.text[:400]
    # a files part named like the scene would replace the scene document with the mesh
    r = _upload(http, _scene("t.obj"), [("t.obj", TRI), ("scene.yaml", b"camera: {}\n")])
    assert r.status_code == 422 and "scene.files['scene.yaml']" in _paths(r), r.text[:400]
    assert "scene's name" in r.text
    ok = _upload(http, _scene("m/t.obj"), [("m/t.obj", TRI)])
    assert ok.status_code == 201, ok.text[:400]


def test_the_scene_store_applies_the_same_name_rule_to_stored_records(redis_server, tmp_path):
    from lightnet.distribution.keys import scene as scene_key
    from lightnet.errors import ClusterError
    from lightnet.cluster.scenestore import digest, fetch_scene
    r = redis_server.client()
    main = "scene.yaml"
    for name in ("m\\t.obj", ".", "a/./b.obj"):
        files = {main: _scene(), name: TRI}
        d = digest(files, main)
        r.set(scene_key(d), msgpack.packb({"main": main, "files": files}, use_bin_type=True), ex=60)
        with pytest.raises(ClusterError, match="file name"):
            fetch_scene(r, d, tmp_path / "cache")
    files = {main: _scene(), "a": TRI, "a/b.obj": TRI}  # would be FileExistsError on a worker
    d = digest(files, main)
    r.set(scene_key(d), msgpack.packb({"main": main, "files": files}, use_bin_type=True), ex=60)
    with pytest.raises(ClusterError, match="folder"):
        fetch_scene(r, d, tmp_path / "cache")
    assert not (tmp_path / "cache").exists() or not list((tmp_path / "cache").iterdir())  # no temporary folder


@pytest.mark.parametrize("files, problem", [
    ({b"m.obj": TRI}, r"file name b'm.obj' escapes the scene folder or is unsafe: it is not a string \(a bytes\)"),
    ({"m.obj": "v 0 0 0"}, r"file 'm.obj' is not bytes \(a str\)"),
    ({"m.obj": 7}, r"file 'm.obj' is not bytes \(a int\)")])
def test_a_stored_record_that_cannot_be_hashed_is_refused_naming_the_problem(redis_server, tmp_path, files, problem):
    # names and contents are checked before hashing: such a record was a TypeError from the digest
    from lightnet.distribution.keys import scene as scene_key
    from lightnet.errors import ClusterError
    from lightnet.jobs.intake import scene_info
    from lightnet.cluster.scenestore import fetch_scene
    r = redis_server.client()
    d = "ab" * 32
    record = {"main": "scene.yaml", "files": {"scene.yaml": _scene("m.obj"), **files}}
    r.set(scene_key(d), msgpack.packb(record, use_bin_type=True), ex=60)
    cache = tmp_path / "cache"
    with pytest.raises(ClusterError, match=problem):
        fetch_scene(r, d, cache)
    assert not cache.exists() or not list(cache.iterdir())  # no temporary folder left behind
    assert scene_info(r, d) is None  # the API applies the same rule: not a stored scene


def _chunks(data: bytes, size: int = 16384):
    for i in range(0, len(data), size):
        yield data[i:i + size]


@pytest.mark.parametrize("url, ctype", [("/v1/scenes", "application/yaml"), ("/v1/jobs", "application/json"),
                                        ("/v1/networks/validate", "application/json"),
                                        ("/v1/scenes", "multipart/form-data; boundary=xyz")])
def test_a_chunked_body_over_the_upload_limit_is_413_naming_the_limit(http, url, ctype):
    body = b"--xyz\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"s.yaml\"\r\n\r\n" \
        if ctype.startswith("multipart") else b""
    body += b"#" * (LIMITS["max_upload_bytes"] + 50_000)
    r = http.post(url, content=_chunks(body), headers={"Content-Type": ctype})  # no Content-Length
    assert r.status_code == 413, (url, r.status_code, r.text[:300])
    assert (r.json()["error"], r.json()["limit"], r.json()["field"]) == ("limit", "max_upload_bytes", "upload")
    assert str(LIMITS["max_upload_bytes"]) in r.json()["message"]


def test_a_scene_document_over_the_document_limit_is_413_naming_max_scene_bytes(http):
    big = _scene() + b"#" * DOC_BYTES  # under max_upload_bytes, over the document limit
    for r in (http.post("/v1/scenes", content=big, headers={"Content-Type": "application/yaml"}),
              _upload(http, big, [])):
        assert r.status_code == 413, r.text[:300]
        body = r.json()
        assert (body["error"], body["limit"], body["field"]) == ("limit", "max_scene_bytes", "scene"), body
        assert str(DOC_BYTES) in body["message"] and "LIGHTNET_" not in body["message"], body


def test_a_mesh_that_crashes_the_loader_is_a_short_422_without_private_paths(http):
    mtl = b"newmtl x\nillum inf\n"  # int(inf) in the MTL reader: not a ValueError
    obj = b"mtllib a.mtl\nusemtl x\n" + TRI
    r = _upload(http, _scene("a.obj"), [("a.obj", obj), ("a.mtl", mtl)])
    assert r.status_code == 422, r.text[:400]
    msg = next(p["message"] for p in r.json()["problems"] if "could not be loaded" in p["message"])
    assert "OverflowError" in msg and len(msg) <= 120, msg


def test_load_failure_message_is_cut_and_hides_the_upload_folder(tmp_path):
    from lightnet.jobs.intake import _private
    from lightnet import documents
    root = tmp_path / "lightnet-upload-abc"
    text = _private(f"OSError: cannot open {root}/meshes/a.obj: " + "x" * 200, root)
    assert str(root) not in text and "meshes/a.obj" in text
    assert len(documents.cut(text, 80)) == 80


def test_a_network_over_the_memory_limit_is_422_at_submit_naming_the_node(http):
    sid = http.post("/v1/scenes", content=_scene(), headers={"Content-Type": "application/yaml"}).json()["id"]
    huge = {"network": "huge", "output": "pm",
            "nodes": {"pm": {"op": "photonmap", "params": {"photons": 4_000_000_000}}}}
    r = http.post("/v1/jobs", json={"scene": sid, "network": huge, "spp": 1})
    assert r.status_code == 422, r.text[:400]
    assert "network.nodes.pm.params.photons" in _paths(r), r.json()
    assert "LIGHTNET_MAX_MEMORY" in r.json()["message"]
    small = {**huge, "nodes": {"pm": {"op": "photonmap", "params": {"photons": 1000}}}}
    assert http.post("/v1/jobs", json={"scene": sid, "network": small, "spp": 1}).status_code == 202


def test_a_malformed_worker_stats_entry_does_not_break_the_cluster_view(http, redis_server):
    from lightnet.distribution.keys import SessionKeys
    from lightnet.distribution.options import ClusterOptions
    from lightnet.network.manifest import parse_manifest
    from lightnet.render import RenderSettings
    from lightnet.cluster import session
    r = redis_server.client()
    m = parse_manifest({"network": "n", "output": "d",
                        "nodes": {"d": {"op": "direct", "placement": "cluster", "replicas": 2}}}, "test")
    sid = session.new_session_id("n")
    session.publish(r, session.make_record(sid, m, "0" * 64, RenderSettings(spp=1), ClusterOptions()), m, 60_000)
    keys = SessionKeys(sid)
    r.hset(keys.stats, mapping={"d:0": json.dumps({"requests": 7, "bundles": 2, "in_flight": 0}),
                                "d:1": b"not json", "d:2": json.dumps({"requests": "many"})})
    try:
        got = http.get("/v1/cluster")
        assert got.status_code == 200, got.text[:400]
        sess = next(s for s in got.json()["sessions"] if s["session"] == sid)
        assert sess["nodes"][0]["requests"] == 7  # the good entry counted, the bad ones skipped
    finally:
        session.end(r, sid)


def test_no_cdn_docs_pages_but_the_schema_stays(http):
    # Swagger UI and ReDoc pull their scripts from a CDN: on a cluster without internet a blank page
    assert http.get("/docs").status_code == 404 and http.get("/redoc").status_code == 404
    schema = http.get("/openapi.json")
    assert schema.status_code == 200 and "/v1/scenes" in schema.json()["paths"]
