"""Issue 24, item 2 through the HTTP API: a job whose node asks for more replicas than there are
workers renders with those it has, and its events (and `lightnet submit`) say so once."""

from __future__ import annotations

import subprocess
import sys

import yaml

from helpers.coordinator import Coordinator, sse
from helpers.scene_docs import scene_file


def test_a_job_with_more_replicas_than_workers_finishes_and_says_so(redis_server, lightop, tmp_path):
    net = tmp_path / "short.yaml"
    net.write_text(yaml.safe_dump({"network": "short24", "output": "d", "nodes": {"d": {
        "op": "direct", "placement": "cluster", "replicas": 3}}}))
    (tmp_path / "coord").mkdir()
    with Coordinator(redis_server.url, tmp_path / "coord", concurrency=1) as coord:
        p = subprocess.run([sys.executable, "-m", "lightnet.cli", "submit", str(scene_file(tmp_path, 16)),
                            "--network", str(net), "--spp", "1", "--server", coord.url,
                            "-o", str(tmp_path / "o.exr"), "--json"], capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        assert p.stderr.count("1 of 3 replicas have a worker") == 1, p.stderr
        job = yaml.safe_load(p.stdout)
        assert job["state"] == "done"
        with coord.client() as http:
            events = list(sse(http, job["id"]))
        notices = [d["message"] for _, kind, d in events if kind == "notice"]
        assert len(notices) == 1 and "node d: 1 of 3 replicas have a worker" in notices[0], notices
