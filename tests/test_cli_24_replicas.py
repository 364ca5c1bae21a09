"""Issue 24, item 2: a node whose replicas exceed the connected workers never hangs: it renders with
the replicas it has and says so once (the notice, the session's report), the image unchanged."""

from __future__ import annotations

import subprocess
import sys

import yaml

from helpers.cluster import cluster, embedded, max_rel_diff, pathtrace_net, plugin_workers, settings
from helpers.scene_docs import scene_file


def test_more_replicas_than_workers_renders_with_those_it_has(redis_server, tmp_path):
    (tmp_path / "w").mkdir()
    w = plugin_workers(redis_server.url, tmp_path / "w")
    try:
        p = w.start("lightop", "--network", "short")
        w.wait_alive(redis_server.client(), "lightop", [p.name])
        m = pathtrace_net("short", replicas=3)            # 3 replicas, 1 worker
        sp = scene_file(tmp_path, 16)
        st = settings(spp=1)
        res, coord = cluster(redis_server.url, sp, m, st, no_worker_timeout=4.0)
        report = coord.last_report
        said = [n for n in report["notices"] if "replicas have a worker" in n]
        assert said == ["node pt: 1 of 3 replicas have a worker; rendering with 1 (start more `lightnet serve "
                        "lightop` workers for all 3)"], report["notices"]
        assert report["replicas"] == {"pt": {"replicas_alive": 1, "replicas": 3}}
        assert len(report["lighting"]) == 1                # the one replica set up
        assert max_rel_diff(res.image, embedded(sp, m, st)) <= 1e-5

        # the same from the command line: the notice on stderr, exit 0
        net = tmp_path / "short.yaml"
        net.write_text(yaml.safe_dump({"network": "short", "output": "pt", "nodes": {"pt": {
            "op": "pathtrace", "params": {"max_diffuse_bounces": 3}, "placement": "cluster", "replicas": 3}}}))
        cli = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(sp), "--network", str(net),
                              "--cluster", redis_server.url, "--spp", "1", "-o", str(tmp_path / "o.exr")],
                             capture_output=True, text=True, timeout=120)
        assert cli.returncode == 0, cli.stderr
        assert cli.stderr.count("1 of 3 replicas have a worker") == 1, cli.stderr
    finally:
        w.stop_all()


def test_an_overridden_or_dict_scene_reaches_the_workers_as_given(redis_server, tmp_path):
    """The Python API on a cluster: the workers light the scene the defines made, not the file."""
    import lightnet
    (tmp_path / "w").mkdir()
    w = plugin_workers(redis_server.url, tmp_path / "w")
    try:
        p = w.start("lightop", "--network", "over24")
        w.wait_alive(redis_server.client(), "lightop", [p.name])
        sp = scene_file(tmp_path, 16)
        doc = yaml.safe_load(sp.read_text())
        mat = next(iter(doc["materials"]))
        net = {"network": "over24", "output": "d", "nodes": {"d": {"op": "direct", "placement": "cluster"}}}
        defines = {f"materials.{mat}.reflectance": 0.2}
        on_cluster = lightnet.render(sp, net, spp=1, cluster=redis_server.url, defines=defines, threads=2)
        here = lightnet.render(sp, net, spp=1, defines=defines, threads=2)
        plain = lightnet.render(sp, net, spp=1, threads=2)
        assert max_rel_diff(on_cluster, here) <= 1e-5
        assert max_rel_diff(plain, here) > 0.1          # the define changed the light the workers computed
        doc["materials"][mat]["reflectance"] = 0.2
        from_dict = lightnet.render(doc, net, spp=1, cluster=redis_server.url, threads=2)
        assert max_rel_diff(from_dict, here) <= 1e-5
    finally:
        w.stop_all()


def test_a_loaded_scene_renders_on_a_cluster_too(redis_server, tmp_path):
    import lightnet
    (tmp_path / "w").mkdir()
    w = plugin_workers(redis_server.url, tmp_path / "w")
    try:
        p = w.start("lightop", "--network", "loaded24")
        w.wait_alive(redis_server.client(), "lightop", [p.name])
        sp = scene_file(tmp_path, 16)
        net = {"network": "loaded24", "output": "d", "nodes": {"d": {"op": "direct", "placement": "cluster"}}}
        scene = lightnet.load_scene(sp)
        on_cluster = lightnet.render(scene, net, spp=1, cluster=redis_server.url, threads=2)
        assert max_rel_diff(on_cluster, lightnet.render(sp, net, spp=1, threads=2)) <= 1e-5
    finally:
        w.stop_all()
