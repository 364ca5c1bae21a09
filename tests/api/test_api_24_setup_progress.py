"""Issue 24, item 2 on a cluster: a job's lighting setup is no silent wait. The replicas publish
their fanned-out setup's progress (distribution/fanout.py, keys.setup_progress), the job runner
turns it into ``setup`` events (node, stage, done, total) before the first tile, and
``lightnet submit`` shows them."""

from __future__ import annotations

import subprocess
import sys

import yaml

from helpers.coordinator import Coordinator, sse
from helpers.scene_docs import scene_file


def _net(tmp_path, nodes: dict, output: str):
    net = tmp_path / f"{output}.yaml"
    net.write_text(yaml.safe_dump({"network": f"setup24{output}", "output": output, "nodes": nodes}))
    return net


def _submit(coord, tmp_path, net):
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "submit", str(scene_file(tmp_path, 12)),
                        "--network", str(net), "--spp", "1", "--server", coord.url,
                        "-o", str(tmp_path / "o.exr"), "--json"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    job = yaml.safe_load(p.stdout)
    assert job["state"] == "done"
    with coord.client() as http:
        events = list(sse(http, job["id"]))
    return p, events


def _before_first_tile(events):
    kinds = [kind for _, kind, _ in events]
    first_tile = kinds.index("tile")
    setup = [(i, d) for i, (_, kind, d) in enumerate(events) if kind == "setup"]
    assert setup, kinds
    assert all(i < first_tile for i, _ in setup), kinds
    return [d for _, d in setup]


def test_photon_shooting_on_the_cluster_emits_setup_events_before_the_first_tile(redis_server, lightop, tmp_path):
    net = _net(tmp_path, {"g": {"op": "photonmap", "placement": "cluster", "params": {
        "map": "global", "photons": 20000, "chunk_size": 1000, "k": 20}}}, "g")
    (tmp_path / "coord").mkdir()
    with Coordinator(redis_server.url, tmp_path / "coord", concurrency=1) as coord:
        p, events = _submit(coord, tmp_path, net)
    setup = _before_first_tile(events)
    assert {d["node"] for d in setup} == {"g"}
    assert {d["stage"] for d in setup} == {"global photons, tasks"}
    done = [d["done"] for d in setup]
    assert done == sorted(done) and setup[-1]["done"] == setup[-1]["total"] == 20, setup
    # the submitting CLI shows them (stderr is a pipe here: plain lines)
    assert "lightnet: lighting setup: global photons, tasks 20/20 (node g)" in p.stderr, p.stderr


def test_irradiance_cache_rounds_on_the_cluster_emit_setup_events(redis_server, lightop, tmp_path):
    net = _net(tmp_path, {"direct": {"op": "direct"},
                          "ind": {"op": "irradiance_gradients", "inputs": ["direct"], "placement": "cluster",
                                  "params": {"prepass_spp": 1, "M": 4, "N": 8}}}, "ind")
    (tmp_path / "coord").mkdir()
    with Coordinator(redis_server.url, tmp_path / "coord", concurrency=1) as coord:
        _, events = _submit(coord, tmp_path, net)
    setup = [d for d in _before_first_tile(events) if d["node"] == "ind"]
    stages = [d["stage"] for d in setup]
    assert stages[0] == "irradiance cache round 1, 0 records, tasks", stages
    assert all(s.startswith("irradiance cache round ") for s in stages), stages
    rounds = [int(s.split()[3].rstrip(",")) for s in stages]
    assert rounds == sorted(rounds), stages          # rounds in order, each ending at its total
    assert sorted(set(rounds)) == list(range(1, rounds[-1] + 1)) and rounds[-1] >= 2, stages   # none missed
    ends = {}
    for d, rnd in zip(setup, rounds):
        ends[rnd] = d
    assert all(d["done"] == d["total"] > 0 for d in ends.values()), ends
    records = [int(s.split()[4].replace(",", "")) for s in stages]
    assert records == sorted(records) and records[-1] > 0, stages   # the cache grows round by round


def test_render_on_the_cluster_shows_the_replicas_setup_progress(redis_server, lightop, tmp_path):
    net = _net(tmp_path, {"g": {"op": "photonmap", "placement": "cluster", "params": {
        "map": "global", "photons": 12000, "chunk_size": 1000, "k": 20}}}, "g")
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene_file(tmp_path, 12)),
                        "--network", str(net), "--spp", "1", "--cluster", redis_server.url,
                        "-o", str(tmp_path / "c.exr")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "lightnet: lighting setup: global photons, tasks 12/12 (node g)" in p.stderr, p.stderr
    assert p.stderr.index("lighting setup: global photons") < p.stderr.index(" tiles ")
