"""Each cluster node's cost, from what its hosts measured (docs/distribution.md, "The cost model").

A serving worker publishes per replica (its entry ``node:replica`` in ``ln:{SID}:stats``, parsed
by ``stats.parse_stats``): requests and bundles served, CPU seconds in ``op.compute`` (the compute
thread's ``thread_time`` plus its pool tasks', ``lightnet.cpuclock``), the bytes of the request
and reply messages as the codec frames them (``wire_*``) and of their arrays' data (``bytes_*``),
the setup's CPU and wall seconds, and the resident memory its setup added (an RSS delta of the
worker process, measured, not the memory estimate). ``node_costs`` merges a node's replicas into
one ``NodeCost``; ``save``/``load`` keep the latest per (scene digest, network digest) in Redis for
``COST_TTL_S``, so a later job on the same scene and network starts from it.

The key lives under the job store's hash tag (``keys.cost_model``); every command here names one
key, so it works on a Redis Cluster too.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import asdict, dataclass

import redis

from ..distribution import keys
from ..distribution.placement import cluster_nodes
from ..network.manifest import Manifest
from .stats import parse_stats

COST_TTL_S = 30 * 24 * 3600   # a scene + network not rendered for a month has its model dropped
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


@dataclass
class NodeCost:
    """One node's measured cost over its replicas in one frame (or a stored one: ``source``)."""

    requests: int = 0                 # requests its replicas served
    bundles: int = 0                  # bundles they took from their streams (0 for an in-group member)
    replicas: int = 0                 # replicas that reported
    cpu_s: float = 0.0                # CPU seconds in compute, all replicas
    cpu_s_per_request: float = 0.0
    compute_s: float = 0.0            # wall seconds in compute, all replicas (threads overlap)
    setup_s: float = 0.0              # the slowest replica's setup, wall seconds
    setup_cpu_s: float = 0.0          # every replica's setup CPU seconds together
    bytes_in: int = 0                 # request arrays' bytes (data buffers as the codec frames them)
    bytes_out: int = 0                # reply arrays' bytes
    wire_in: int = 0                  # whole request messages' bytes (header, framing, arrays)
    wire_out: int = 0                 # whole reply messages' bytes
    bytes_in_per_request: float = 0.0
    bytes_out_per_request: float = 0.0
    memory_bytes: int = 0             # the largest replica's RSS growth over its build and setup
    source: str = "measured"          # measured (this job's frame) | stored (an earlier job's)

    def as_dict(self) -> dict:
        return asdict(self)


def rss_bytes() -> int:
    """This process's resident memory now (Linux /proc; 0 where that is not readable)."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError):
        return 0


def _ratio(a: float, n: int) -> float:
    return a / n if n > 0 else 0.0


def merge(entries: list[dict]) -> NodeCost:
    """One node's cost from its replicas' parsed stats entries (``parse_stats`` dicts)."""
    c = NodeCost(replicas=len(entries))
    for e in entries:
        c.requests += e["requests"]
        c.bundles += e["bundles"]
        c.cpu_s += e["cpu_seconds"]
        c.compute_s += e["compute_seconds"]
        c.setup_s = max(c.setup_s, e["setup_seconds"])
        c.setup_cpu_s += e["setup_cpu_seconds"]
        c.memory_bytes = max(c.memory_bytes, e["memory_bytes"])
        for f in ("bytes_in", "bytes_out", "wire_in", "wire_out"):
            setattr(c, f, getattr(c, f) + e[f])
    c.cpu_s, c.compute_s = round(c.cpu_s, 6), round(c.compute_s, 6)
    c.setup_s, c.setup_cpu_s = round(c.setup_s, 6), round(c.setup_cpu_s, 6)
    c.cpu_s_per_request = _ratio(c.cpu_s, c.requests)
    c.bytes_in_per_request = _ratio(c.bytes_in, c.requests)
    c.bytes_out_per_request = _ratio(c.bytes_out, c.requests)
    return c


def node_costs(raw: dict, manifest: Manifest) -> dict[str, NodeCost]:
    """Every cluster node's cost from a session's stats hash (``HGETALL ln:{SID}:stats``, bytes or
    str keys): a node's replicas ``node:0..replicas-1`` merged; a mux service's entry
    (``node:mux``) is left out (it counts again what it passes on), and so is a malformed entry."""
    parsed: dict[str, dict] = {}
    for k, v in raw.items():
        got = parse_stats(v)
        if got is not None:
            parsed[k.decode(errors="replace") if isinstance(k, bytes) else k] = got
    out = {}
    for spec in cluster_nodes(manifest):
        mine = [parsed[f] for f in (f"{spec.name}:{i}" for i in range(spec.replicas)) if f in parsed]
        if mine:
            out[spec.name] = merge(mine)
    return out


def network_digest(manifest_doc: dict, placement: str = "manifest") -> str:
    """A network's identity for the model: its manifest document (canonical JSON) and placement."""
    body = json.dumps({"manifest": manifest_doc, "placement": placement}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode()).hexdigest()[:32]


def save(r: redis.Redis, scene: str, network: str, costs: dict[str, NodeCost], ttl_s: int = COST_TTL_S) -> None:
    """Keep ``costs`` as the model of (scene, network), replacing the last one, for ``ttl_s``."""
    doc = {n: {**c.as_dict(), "source": "stored"} for n, c in costs.items()}
    r.set(keys.cost_model(scene, network), json.dumps(doc, sort_keys=True), ex=ttl_s)


def load(r: redis.Redis, scene: str, network: str) -> dict[str, NodeCost]:
    """The stored model of (scene, network); empty if none (or it is not one: anyone may write Redis)."""
    got = parse(r.get(keys.cost_model(scene, network)))
    return {n: NodeCost(**{**c.as_dict(), "source": "stored"}) for n, c in got.items()}


def parse(raw) -> dict[str, NodeCost]:
    """Node costs from JSON (a stored model, a job record's ``cost``): each node's entry kept only
    if every field is a non-negative finite number (``source`` one of measured, stored); {} for
    anything that is not such a map."""
    if raw is None:
        return {}
    try:
        doc = json.loads(raw)
    except (ValueError, TypeError):
        return {}
    if not isinstance(doc, dict):
        return {}
    out = {}
    fields = NodeCost.__dataclass_fields__
    for name, d in doc.items():
        if not isinstance(d, dict):
            continue
        vals = {}
        for f, spec in fields.items():
            v = d.get(f)
            if f == "source":
                vals[f] = v if v in ("measured", "stored") else "stored"
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                vals = None
                break
            else:
                vals[f] = int(v) if spec.type in ("int", int) else float(v)
        if vals is not None:
            out[name] = NodeCost(**vals)
    return out


def as_record(costs: dict[str, NodeCost]) -> dict[str, dict]:
    """The job record's ``cost`` field: node -> its cost as a plain dict."""
    return {n: c.as_dict() for n, c in costs.items()}
