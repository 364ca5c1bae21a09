"""What the cluster benchmarks (cluster_cpu.py, scaling.py, broker.py) share: the nodes each network
places on the cluster (the issue's table), CPU time of the cluster's processes from /proc, and a
resized Cornell box."""

from __future__ import annotations

import copy
import os
import tempfile
from pathlib import Path

from lightnet.network import load_manifest, parse_manifest
from lightnet.cluster.local import LocalCluster

import tests_on_path  # noqa: F401  (tests/ on sys.path: the test helpers)
from helpers.scene_docs import scene_file

REPO = Path(__file__).resolve().parents[1]
# Which nodes of each network the cluster variants place on the cluster.
PLACED = {"pathtrace": ["pathtrace"], "gi": ["direct", "caustics", "global", "indirect"]}
# The grouped variants (--groups): these nodes on the cluster in one collocation group, so one
# worker hosts them all and only the entry nodes (asked by the renderer) are reached through Redis.
GROUPED = {"gi": {"lighting": ["direct", "caustics", "global", "gather", "indirect", "total"]}}
TICK = os.sysconf("SC_CLK_TCK")


def proc_cpu(pid: int) -> float:
    """utime + stime of a process (all its threads), in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def cpu_seconds(c: LocalCluster) -> dict[str, float]:
    """CPU seconds so far of this process ("client"), the cluster's redis-server ("redis") and each
    of its workers ("worker0", "worker1", ...)."""
    pids = {"client": os.getpid(), "redis": c.redis.proc.pid,
            **{f"worker{i}": p.pid for i, p in enumerate(c.workers.procs)}}
    return {k: proc_cpu(pid) for k, pid in pids.items()}


def scene_copy(size: int) -> Path:
    """The Cornell box at ``size`` x ``size`` in a folder of its own (left for the OS to clean)."""
    return scene_file(Path(tempfile.mkdtemp()), size)


def placed(name: str, replicas: int, network: str, grouped: bool = False):
    """Preset ``name`` with the nodes of PLACED on the cluster, ``replicas`` each, named ``network``;
    ``grouped``: the nodes of GROUPED[name] instead, each in its group."""
    doc = copy.deepcopy(load_manifest(name).raw)
    doc["network"] = network
    groups = GROUPED.get(name, {}) if grouped else {}
    nodes = [n for ns in groups.values() for n in ns] if groups else PLACED.get(name, list(doc["nodes"]))
    for node in nodes:
        doc["nodes"][node]["placement"], doc["nodes"][node]["replicas"] = "cluster", replicas
    for g, ns in groups.items():
        for node in ns:
            doc["nodes"][node]["group"] = g
    how = " grouped" if groups else ""
    return parse_manifest(doc, source=f"{name} on {replicas} cluster replica(s) per node{how}")
