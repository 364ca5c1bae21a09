"""The coordinator's HTTP API against a real redis-server, a real lightop worker and a real uvicorn
(``lightnet serve coordinator``) on a free port: scenes, jobs, images, events, errors, limits, cluster,
health and metrics. Images are compared with the embedded render of the same job."""

from __future__ import annotations

import json

import pytest
import yaml

from lightnet.distribution.keys import SESSION_JOBS, SESSIONS, JobKeys
from lightnet.cluster.local import wait_until

from helpers.cluster import left_behind, max_rel_diff
from helpers.coordinator import Coordinator, embedded, exr_from, preset, sse
from helpers.jobs import wait_job
from helpers.scene_docs import CORNELL, scene_doc, scene_file

LIMITS = {"max_spp": 64, "max_width": 128, "max_height": 128, "max_upload_bytes": 200_000, "max_meshes": 2,
          "max_queued_jobs": 50}


@pytest.fixture(scope="module")
def coord(redis_server, lightop, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("coord"), env={"LIGHTNET_LIMITS": json.dumps(LIMITS)}) as c:
        yield c


@pytest.fixture(scope="module")
def cornell_id(http):
    r = http.post("/v1/scenes", content=CORNELL.read_bytes(), headers={"Content-Type": "application/yaml"})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_health_ready_and_openapi(http):
    assert http.get("/healthz").json() == {"status": "ok"}
    assert http.get("/readyz").json()["status"] == "ready"
    schema = http.get("/openapi.json").json()
    for path in ("/v1/scenes", "/v1/jobs", "/v1/jobs/{job_id}", "/v1/jobs/{job_id}/image.exr",
                 "/v1/jobs/{job_id}/image.png", "/v1/jobs/{job_id}/events", "/v1/networks",
                 "/v1/networks/validate", "/v1/cluster", "/healthz", "/readyz", "/metrics"):
        assert path in schema["paths"], path
    job = schema["components"]["schemas"]["Job"]
    assert job.get("examples"), "the Job model carries an example"
    assert "202" in schema["paths"]["/v1/jobs"]["post"]["responses"]


def test_scene_upload_forms_and_lookup(http, cornell_id):
    doc = scene_doc()
    r = http.post("/v1/scenes", json=doc)
    assert r.status_code == 201
    info = r.json()
    assert r.headers["location"] == f"/v1/scenes/{info['id']}"
    assert info["camera"] == {"width": 256, "height": 256} and info["meshes"] == 0
    got = http.get(f"/v1/scenes/{cornell_id}")
    assert got.status_code == 200 and got.json()["id"] == cornell_id and got.json()["main"] == "scene.yaml"
    assert http.get("/v1/scenes/" + "0" * 64).status_code == 404
    assert http.get("/v1/scenes/nope").json()["error"] == "not_found"


def test_multipart_scene_with_a_mesh_renders_like_embedded(http, tmp_path):
    obj = "v -0.3 -1 -0.3\nv 0.3 -1 -0.3\nv 0 -0.4 0\nf 1 2 3\n"
    doc = scene_doc(width=32)
    doc["shapes"].append({"type": "mesh", "file": "meshes/tri.obj", "material": "white"})
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tri.obj").write_text(obj)
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(doc))
    r = http.post("/v1/scenes", files=[("scene", ("scene.yaml", (tmp_path / "scene.yaml").read_bytes())),
                                       ("files", ("meshes/tri.obj", obj.encode()))])
    assert r.status_code == 201, r.text
    assert r.json()["meshes"] == 1 and {f["name"] for f in r.json()["files"]} == {"scene.yaml", "meshes/tri.obj"}
    j = http.post("/v1/jobs", json={"scene": r.json()["id"], "network": "direct", "spp": 2, "seed": 5}).json()
    assert wait_job(http, j["id"])["state"] == "done"
    got, _ = exr_from(http.get(f"/v1/jobs/{j['id']}/image.exr").content, tmp_path)
    want, _ = embedded(tmp_path / "scene.yaml", preset("direct"), 2, 5)
    assert got.shape == (32, 32, 3) and max_rel_diff(got, want) <= 1e-5


def test_mesh_paths_must_name_uploaded_files(http):
    doc = scene_doc()
    doc["shapes"].append({"type": "mesh", "file": "/etc/hostname", "material": "white"})
    doc["shapes"].append({"type": "mesh", "file": "../outside.obj", "material": "white"})
    r = http.post("/v1/scenes", json=doc)
    assert r.status_code == 422
    body = r.json()
    assert body["error"] == "validation"
    paths = [p["path"] for p in body["problems"]]
    assert any(p.startswith("scene.shapes[") for p in paths), body
    assert paths == ["scene.shapes[8].file", "scene.shapes[9].file"], body
    assert all("escapes" in p["message"] or "uploaded files" in p["message"] for p in body["problems"]), body


def test_invalid_scene_lists_every_problem_with_its_path(http):
    doc = scene_doc()
    doc["camera"]["width"] = -3
    doc["shapes"][0]["material"] = "gold"
    doc["colour"] = 1
    r = http.post("/v1/scenes", json=doc)
    assert r.status_code == 422
    probs = r.json()["problems"]
    paths = {p["path"] for p in probs}
    assert len(probs) >= 3, probs
    assert "scene.camera.width" in paths and any("shapes[0].material" in p for p in paths), paths
    bad_yaml = http.post("/v1/scenes", content=b"camera: [", headers={"Content-Type": "application/yaml"})
    assert bad_yaml.status_code == 422 and "YAML" in bad_yaml.json()["message"]
    assert http.post("/v1/scenes", content=b"x", headers={"Content-Type": "text/plain"}).status_code == 415


def test_hostile_documents_over_http_are_422_naming_the_problem(http):
    # network input goes through the same hardened reader as files: a billion-alias YAML stops at
    # the expansion limit, duplicate keys are refused (a plain yaml.safe_load accepts both)
    lines = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"l{i}: &l{i} [" + ",".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, 9)]
    bomb = "\n".join(lines).encode()
    dup = yaml.safe_dump(scene_doc()).encode() + b"camera: {}\n"
    for url, body, what in (("/v1/scenes", bomb, "aliases are expanded"),
                            ("/v1/networks/validate", bomb + b"\noutput: n\n", "aliases are expanded"),
                            ("/v1/scenes", dup, "duplicate key")):
        r = http.post(url, content=body, headers={"Content-Type": "application/yaml"})
        assert r.status_code == 422, (url, r.status_code, r.text[:300])
        assert what in r.text, (url, r.text[:300])


def test_limits_name_the_limit_and_the_field(http, cornell_id):
    r = http.post("/v1/jobs", json={"scene": cornell_id, "spp": 65})
    assert r.status_code == 422
    assert (r.json()["error"], r.json()["limit"], r.json()["field"]) == ("limit", "max_spp", "spp")
    r = http.post("/v1/jobs", json={"scene": cornell_id, "width": 129, "height": 64})
    assert r.status_code == 422 and r.json()["limit"] == "max_width" and r.json()["field"] == "width"
    r = http.post("/v1/jobs", json={"scene": cornell_id})  # the stored scene is 256x256 > max 128
    assert r.status_code == 422 and r.json()["limit"] == "max_width"
    r = http.post("/v1/scenes", content=b"#" * 200_001, headers={"Content-Type": "application/yaml"})
    assert r.status_code == 413 and r.json()["limit"] == "max_upload_bytes"
    files = [("scene", ("scene.yaml", CORNELL.read_bytes()))] + [("files", (f"m{i}.obj", b"v 0 0 0\n"))
                                                                 for i in range(3)]
    r = http.post("/v1/scenes", files=files)
    assert r.status_code == 422 and r.json()["limit"] == "max_meshes" and r.json()["field"] == "files"
    many = files + [("files", (f"n{i}.obj", b"v 0 0 0\n")) for i in range(10)]  # past the parser's own cap
    r = http.post("/v1/scenes", files=many)
    assert r.status_code == 422 and r.json()["limit"] == "max_meshes", r.text


def test_job_request_validation(http, cornell_id):
    r = http.post("/v1/jobs", json={"scene": cornell_id, "spp": 0, "colour": "red", "priority": 1000})
    assert r.status_code == 422
    paths = {p["path"] for p in r.json()["problems"]}
    assert {"spp", "colour", "priority"} <= paths, paths
    r = http.post("/v1/jobs", json={"scene": "f" * 64, "width": 32, "height": 32})
    assert r.status_code == 422 and r.json()["problems"][0]["path"] == "scene"
    r = http.post("/v1/jobs", json={"scene": cornell_id, "width": 32, "height": 32, "network": "nope"})
    assert r.status_code == 422 and "unknown preset" in r.json()["message"]
    bad = {"network": "x", "output": "missing", "nodes": {"a": {"op": "warp-drive"}, "b": {"op": "direct",
                                                                                             "inputs": ["zzz"]}}}
    r = http.post("/v1/jobs", json={"scene": cornell_id, "width": 32, "height": 32, "network": bad})
    assert r.status_code == 422
    paths = {p["path"] for p in r.json()["problems"]}
    assert {"network.nodes.a.op", "network.output", "network.nodes.b.inputs[0]"} <= paths, paths


def test_unknown_ids_are_404(http):
    for method, url in (("GET", "/v1/jobs/j-0000000000000000"), ("DELETE", "/v1/jobs/nope"),
                        ("GET", "/v1/jobs/nope/image.exr"), ("GET", "/v1/jobs/nope/image.png"),
                        ("GET", "/v1/jobs/nope/events")):
        r = http.request(method, url)
        assert r.status_code == 404 and r.json()["error"] == "not_found", (method, url, r.text)


def test_networks_and_validation(http):
    nets = {n["name"]: n for n in http.get("/v1/networks").json()["networks"]}
    assert {"direct", "pathtrace", "gi"} <= set(nets)
    gi = nets["gi"]
    assert gi["output"] == "total" and {n["name"] for n in gi["nodes"]} >= {"direct", "caustics", "indirect"}
    assert next(n for n in gi["nodes"] if n["name"] == "total")["inputs"] == ["direct", "caustics", "indirect"]
    ok = http.post("/v1/networks/validate", json=preset("pathtrace"))
    assert ok.status_code == 200 and ok.json()["output"] == "pathtrace"
    y = http.post("/v1/networks/validate", content=yaml.safe_dump(preset("direct")).encode(),
                  headers={"Content-Type": "application/yaml"})
    assert y.status_code == 200
    bad = http.post("/v1/networks/validate", json={"output": "a", "nodes": {"a": {"op": "direct", "bogus": 1,
                                                                                 "inputs": ["a"]}}})
    assert bad.status_code == 422 and len(bad.json()["problems"]) >= 2, bad.json()


def test_job_renders_like_embedded_with_layers_events_and_resume(http, cornell_id, tmp_path):
    r = http.post("/v1/jobs", json={"scene": cornell_id, "network": "direct", "spp": 4, "width": 48, "height": 40,
                                    "tile_size": 16, "aovs": True, "seed": 7, "placement": "cluster"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}" and job["state"] == "queued"
    events = sse(http, job["id"])
    kinds = [k for _, k, _ in events]
    states = [d["state"] for _, k, d in events if k == "state"]
    assert states[0] == "queued" and states[-1] == "done" and "rendering" in states, states
    tiles = [d for _, k, d in events if k == "tile"]
    assert len(tiles) == 3 * 3 and sorted(t["index"] for t in tiles) == list(range(9))
    assert {t["x1"] - t["x0"] for t in tiles} == {16} and max(t["done"] for t in tiles) == 9
    assert {"attempt", "phase"} <= set(kinds)
    # resume after the third event: exactly the rest, in order
    ids = [e for e, _, _ in events]
    rest = sse(http, job["id"], last_event_id=ids[2])
    assert [e for e, _, _ in rest] == ids[3:]
    done = http.get(f"/v1/jobs/{job['id']}").json()
    assert done["tiles"] == {"done": 9, "total": 9} and done["layers"] == ["direct"]
    assert set(done["phases"]) >= {"session setup", "lighting setup", "renderer setup", "render frame"}
    assert done["nodes"][0]["requests"] > 0, "the cluster node's requests are counted"
    doc = scene_file(tmp_path, 48, height=40)
    want, want_aovs = embedded(doc, preset("direct"), 4, 7, tile=16, aovs=True)
    got, layers = exr_from(http.get(f"/v1/jobs/{job['id']}/image.exr").content, tmp_path)
    assert max_rel_diff(got, want) <= 1e-5
    assert max_rel_diff(layers["direct"], want_aovs["direct"]) <= 1e-5
    lay, _ = exr_from(http.get(f"/v1/jobs/{job['id']}/image.exr", params={"layer": "direct"}).content, tmp_path)
    assert max_rel_diff(lay, want_aovs["direct"]) <= 1e-5
    png = http.get(f"/v1/jobs/{job['id']}/image.png", params={"exposure": 1})
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert http.get(f"/v1/jobs/{job['id']}/image.png", params={"layer": "nope"}).status_code == 404
    listed = http.get("/v1/jobs", params={"state": "done"}).json()["jobs"]
    assert job["id"] in [j["id"] for j in listed]


def test_partial_image_cluster_view_and_cancel(http, coord, cornell_id, redis_server):
    """A cluster job that cannot start (no worker serves node `zzz`): the cluster view shows its session,
    the partial image is black, DELETE ends the session and removes its keys."""
    r = redis_server.client()
    manifest = {"network": "stuck", "output": "zzz",
                "nodes": {"zzz": {"op": "direct", "placement": "cluster", "replicas": 2}}}
    # the one lightop worker takes replica 0; replica 1 has no worker, so setup waits
    j = http.post("/v1/jobs", json={"scene": cornell_id, "network": manifest, "spp": 1, "width": 32,
                                    "height": 32}).json()
    wait_until(lambda: http.get(f"/v1/jobs/{j['id']}").json()["state"] == "setup", 60, "job in setup")
    sess = wait_until(lambda: next((s for s in http.get("/v1/cluster").json()["sessions"] if s["job"] == j["id"]),
                                   None), 30, "the job's session in /v1/cluster")
    node = sess["nodes"][0]
    assert node["name"] == "zzz" and node["replicas"] == 2
    assert {"stream_length", "pending", "waiting", "in_flight", "requests_per_s", "bundles_per_s"} <= set(node)
    wait_until(lambda: next(s for s in http.get("/v1/cluster").json()["sessions"] if s["job"] == j["id"])
               ["nodes"][0]["replicas_alive"] == 1, 30, "the one worker holds replica 0", poll=0.3)
    cl = http.get("/v1/cluster").json()
    assert len(cl["workers"]["lightop"]) == 1 and len(cl["workers"]["coordinator"]) == 1
    img, _ = exr_from(http.get(f"/v1/jobs/{j['id']}/image.exr").content, coord.data_dir)
    assert img.shape == (32, 32, 3) and not img.any()
    metrics = http.get("/metrics").text
    assert 'lightnet_workers{kind="lightop"} 1.0' in metrics
    assert 'lightnet_node_stream_length{node="zzz"}' in metrics   # per node, summed over sessions
    assert sess["session"] not in metrics   # no per-session series (issue 24)
    assert 'lightnet_jobs{state="setup"} 1.0' in metrics
    d = http.delete(f"/v1/jobs/{j['id']}")
    assert d.status_code == 200 and d.json()["state"] == "cancelled" and d.json()["reason"]
    wait_until(lambda: not left_behind(r, sess["session"]), 10, "the session's keys removed")
    assert not r.exists(JobKeys(j["id"]).tiles) and not r.exists(JobKeys(j["id"]).lease)
    assert not r.hexists(SESSIONS, sess["session"])
    assert http.get(f"/v1/jobs/{j['id']}/image.png").status_code == 409
    states = [d["state"] for _, k, d in sse(http, j["id"]) if k == "state"]
    assert states[-1] == "cancelled"
    # the worker is still serving: the next job completes
    n = http.post("/v1/jobs", json={"scene": cornell_id, "network": "direct", "spp": 1, "width": 16,
                                    "height": 16, "placement": "cluster"}).json()
    assert wait_job(http, n["id"])["state"] == "done"
    assert wait_job(http, j["id"])["state"] == "cancelled"  # nothing brought it back


def test_cli_submit_jobs_cancel(coord, tmp_path):
    import subprocess
    import sys
    small = scene_file(tmp_path, 32)
    doc = yaml.safe_load(small.read_text())  # with a mesh in a subfolder: uploaded with the scene
    doc["shapes"].append({"type": "mesh", "file": "meshes/tri.obj", "material": "white"})
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tri.obj").write_text("v -0.3 -1 -0.3\nv 0.3 -1 -0.3\nv 0 -0.4 0\nf 1 2 3\n")
    small.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out.exr"
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "submit", str(small), "--network", "direct",
                        "--spp", "2", "--seed", "3", "--server", coord.url, "-o", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "32/32" not in p.stderr and "1/1 tiles" in p.stderr, p.stderr  # the progress bar of the events
    got, _ = exr_from(out.read_bytes(), tmp_path)
    want, _ = embedded(small, preset("direct"), 2, 3)
    assert max_rel_diff(got, want) <= 1e-5
    ls = subprocess.run([sys.executable, "-m", "lightnet.cli", "jobs", "--server", coord.url],
                        capture_output=True, text=True, timeout=60)
    assert ls.returncode == 0 and " done " in ls.stdout
    bad = subprocess.run([sys.executable, "-m", "lightnet.cli", "cancel", "j-none", "--server", coord.url],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "not found" in bad.stderr and "Traceback" not in bad.stderr
    over = subprocess.run([sys.executable, "-m", "lightnet.cli", "submit", str(small), "--spp", "1000",
                           "--server", coord.url], capture_output=True, text=True, timeout=60)
    assert over.returncode == 2 and "max_spp" in over.stderr


def test_image_while_queued_is_partial(http, cornell_id):
    j = http.post("/v1/jobs", json={"scene": cornell_id, "network": "direct", "spp": 1, "width": 16,
                                    "height": 16, "priority": 5}).json()
    r = http.get(f"/v1/jobs/{j['id']}/image.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert wait_job(http, j["id"])["state"] == "done"


def test_resolution_override_is_a_new_scene(http, cornell_id):
    """An override of the resolution is a new stored scene; the original is unchanged."""
    j = http.post("/v1/jobs", json={"scene": cornell_id, "width": 20, "height": 10, "spp": 1}).json()
    assert j["scene"] != cornell_id and (j["width"], j["height"]) == (20, 10)
    info = http.get(f"/v1/scenes/{j['scene']}").json()
    assert info["camera"] == {"width": 20, "height": 10}
    assert http.get(f"/v1/scenes/{cornell_id}").json()["camera"]["width"] == 256
    assert wait_job(http, j["id"])["state"] == "done"


def test_cancel_while_rendering_ends_the_session_and_the_worker_leaves_it(http, lightop, cornell_id, redis_server,
                                                                          tmp_path):
    r = redis_server.client()
    j = http.post("/v1/jobs", json={"scene": cornell_id, "network": "pathtrace", "spp": 64, "width": 128,
                                    "height": 128, "tile_size": 16, "placement": "cluster"}).json()
    sse(http, j["id"], stop=lambda ev: ev[1] == "tile")  # rendering, bundles on the way to the worker
    sid = http.get(f"/v1/jobs/{j['id']}").json()["session"]

    def live_rate():
        s = next((s for s in http.get("/v1/cluster").json()["sessions"] if s["session"] == sid), None)
        return s is not None and s["nodes"][0]["requests_per_s"] > 0 and s["nodes"][0]["requests"] > 0
    wait_until(live_rate, 60, "the node's requests/s in /v1/cluster while it renders", poll=0.3)
    # the partial image: every tile reported done so far is there, equal to the embedded render
    seen = [d for _, k, d in sse(http, j["id"], stop=lambda ev: ev[1] == "tile" and ev[2]["done"] >= 2)
            if k == "tile"]
    partial, _ = exr_from(http.get(f"/v1/jobs/{j['id']}/image.exr").content, tmp_path)
    assert http.delete(f"/v1/jobs/{j['id']}").json()["state"] == "cancelled"
    wait_until(lambda: not left_behind(r, sid), 10, "the session's keys removed")
    log = lightop.procs[0].log
    wait_until(lambda: f"leaving session {sid}" in log.read_text(), 10, "the worker leaves the session")
    wait_until(lambda: not r.hexists(SESSION_JOBS, sid), 30, "the driving coordinator let go of it")
    assert not r.exists(JobKeys(j["id"]).tiles), "no late tile brought the job back"
    done = http.get(f"/v1/jobs/{j['id']}").json()
    assert done["state"] == "cancelled" and done["tiles"]["done"] == 0
    want, _ = embedded(scene_file(tmp_path, 128), preset("pathtrace"), 64, 0, tile=16)
    for t in seen:
        region = (slice(t["y0"], t["y1"]), slice(t["x0"], t["x1"]))
        assert partial[region].any() and max_rel_diff(partial[region], want[region]) <= 1e-5, t


def test_metrics_after_jobs(http):
    text = http.get("/metrics").text
    assert 'lightnet_job_phase_seconds_count{phase="render frame"}' in text
    assert "lightnet_job_seconds_count" in text
    done = [ln for ln in text.splitlines() if ln.startswith('lightnet_jobs{state="done"}')]
    assert done and float(done[0].split()[-1]) >= 3
