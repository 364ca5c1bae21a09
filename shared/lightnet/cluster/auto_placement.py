"""``placement: auto``: which nodes run where, with how many replicas, and which share a group,
chosen from the measured cost model when a session opens (docs/distribution.md, "Automatic placement").

``decide`` is a pure function (a manifest, node costs, the number of connected lightop workers ->
each auto node's placement); ``apply`` writes that into a concrete manifest (validated again like
any other), which is what the session publishes, so workers never see ``auto``. An embedded render
builds ``auto`` nodes in-process like ``local`` ones: results never depend on placement, so the
image is the same bit for bit.

The policy, per auto node (a stored model's costs where there are some, a default where not):

* collocation: a node whose Redis hop costs more than its compute (its bundles times
  ``REDIS_S_PER_BUNDLE`` plus its request and reply bytes times ``REDIS_S_PER_BYTE``, above the CPU
  seconds it computed, over the same measured frame) joins its caller, if it has
  exactly one (the renderer, for the output): the caller's group, or ``local`` where the caller is
  the renderer or a node placed ``local``/``threads`` by hand. A node measured inside a group (no
  bundles of its own: its bytes were never on the wire) stays with its caller. A setup-heavy node
  (setup CPU above its frame CPU) is never set up in the renderer: the last auto node on its way
  there stays on the cluster as the root of a group it joins (one hop, a setup spread over
  replicas). A cheap node with several callers joins them when they all end in one cluster group.
  Without a measurement, only ``DEFAULT_CHEAP_OPS`` join their caller.
* replicas: proportional to the node's (or group's) CPU share, for each of the two phases that
  follow one another (setup, then the frame), and the larger of the two: in each phase the heaviest
  unit gets every worker and a unit with share s gets ceil(W x s / heaviest), at least 1, at most W
  (a worker holds at most one replica of a node), so no unit's per-replica load exceeds the
  heaviest's. A photon map's shooting is spread over its replicas (setup fan-out), so a setup-heavy
  node gets replicas for a parallel setup. Without a measurement: W replicas.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

from ..network.manifest import Manifest, parse_manifest
from .cost_model import NodeCost

AUTO = "auto"
RENDERER = ""   # the caller of the output node
# The transport's cost per byte, end to end (encode, Redis, decode; both ways): bench/broker.py with
# one worker moved 918 kB per bundle (721 out, 197 back) at 437 bundles/s = 401 MB/s on the
# development machine (docs/distribution.md, "Broker ceiling"): 2.5 ns a byte.
REDIS_S_PER_BYTE = 2.5e-9
# The transport's cost per bundle (a remote call's round trip: XADD, a worker's read, the reply,
# the caller's wake-up): bench/bundling.py with one request per bundle made 4309 remote calls in
# 3.473 s on the development machine (docs/distribution.md, "Bundling"): 0.8 ms a bundle.
REDIS_S_PER_BUNDLE = 0.8e-3
# Ops that join their only caller when nothing is measured yet: a combine adds its inputs' answers,
# far cheaper than the hop that brings it its requests.
DEFAULT_CHEAP_OPS = frozenset({"combine"})


@dataclass(frozen=True)
class NodePlacement:
    """One auto node's chosen placement."""

    placement: str            # local | cluster
    replicas: int = 1
    group: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def auto_nodes(manifest: Manifest) -> list[str]:
    """The manifest's ``placement: auto`` nodes, in dependency order."""
    return [n for n in manifest.order() if manifest.nodes[n].placement == AUTO]


def callers(manifest: Manifest) -> dict[str, list[str]]:
    """node -> the distinct nodes that take it as an input (RENDERER for the output node)."""
    out: dict[str, list[str]] = {n: [] for n in manifest.nodes}
    for n, spec in manifest.nodes.items():
        for i in dict.fromkeys(spec.inputs):
            out[i].append(n)
    out[manifest.output].append(RENDERER)
    return out


def hop_s(cost: NodeCost) -> float:
    """What the node's Redis hops cost in the measured frame: per bundle and per byte."""
    return cost.bundles * REDIS_S_PER_BUNDLE + (cost.bytes_in + cost.bytes_out) * REDIS_S_PER_BYTE


def hop_bound(cost: NodeCost) -> bool:
    """Whether the node's Redis hops cost more than its compute (measured, the same frame)."""
    return hop_s(cost) > cost.cpu_s


def _cheap(manifest: Manifest, n: str, cost: NodeCost | None) -> bool:
    """Whether the node is worth collocating with its caller(s): hop-bound (measured), measured
    inside a group already, or (unmeasured) one of DEFAULT_CHEAP_OPS; never a sharded map."""
    spec = manifest.nodes[n]
    if spec.shards > 1:
        return False   # a sharded map's shards live on different workers
    if cost is None or cost.requests == 0:
        return spec.op in DEFAULT_CHEAP_OPS
    if cost.bundles == 0:
        return True    # measured inside a group: its bytes never went over Redis
    return hop_bound(cost)


def _setup_heavy(cost: NodeCost | None) -> bool:
    return cost is not None and cost.requests > 0 and cost.setup_cpu_s > cost.cpu_s


def share(cost: NodeCost | None) -> tuple[float, float] | None:
    """A node's CPU seconds (in a frame, in its setup); None where it was not measured."""
    if cost is None or cost.requests == 0:
        return None
    return cost.cpu_s, cost.setup_cpu_s


def decide(manifest: Manifest, costs: dict[str, NodeCost], workers: int) -> dict[str, NodePlacement]:
    """Each auto node's placement for ``workers`` connected lightop workers (at least 1 assumed)
    under ``costs`` (node -> its measured cost; missing nodes get the default). Pure."""
    auto = auto_nodes(manifest)
    w = max(1, int(workers))
    cs = callers(manifest)
    cheap = {n: _cheap(manifest, n, costs.get(n)) for n in auto}
    join: dict[str, str | None] = {}
    for n in auto:   # a cheap node with one caller joins it (not a hand-placed cluster node)
        one = cs[n][0] if len(cs[n]) == 1 else None
        ok = one is not None and (one == RENDERER or manifest.nodes[one].placement != "cluster")
        join[n] = one if cheap[n] and ok else None

    def path(n: str) -> list[str]:
        out = [n]
        while join.get(out[-1]) is not None and out[-1] in join and len(out) <= len(auto):
            out.append(join[out[-1]])
        return out

    def root(n: str) -> str:
        return path(n)[-1]

    # A setup-heavy node is never set up in the renderer: the last auto node on its way there
    # stays on the cluster instead, as the root of a group the node joins (one hop, spread setup).
    for n in auto:
        if _setup_heavy(costs.get(n)):
            p = path(n)
            end = p[-1]
            if end == RENDERER or manifest.nodes[end].placement != AUTO:
                join[[m for m in p if m in join][-1]] = None
    # A cheap node with several callers joins them when they all end in one cluster unit.
    changed = True
    while changed:
        changed = False
        for n in auto:
            if join[n] is None and cheap[n] and len(cs[n]) > 1 and RENDERER not in cs[n]:
                rs = {root(c) for c in cs[n]}
                r = next(iter(rs))
                if len(rs) == 1 and r in join and join[r] is None:
                    join[n] = cs[n][0]
                    changed = True

    roots = {n: root(n) for n in auto}
    units: dict[str, list[str]] = {}   # a cluster root (an auto node joined by no one) -> its members
    for n, r in roots.items():
        if r != RENDERER and manifest.nodes[r].placement == AUTO:
            units.setdefault(r, []).append(n)
    shares = {}
    for r, members in units.items():
        got = [share(costs.get(m)) for m in members]
        # an entry node's CPU includes the in-process members it asks: the unit's share is its largest
        shares[r] = None if any(s is None for s in got) else (max(g[0] for g in got), max(g[1] for g in got))
    known = [s for s in shares.values() if s is not None]
    top = (max((s[0] for s in known), default=0.0), max((s[1] for s in known), default=0.0))

    def replicas(s: tuple[float, float] | None) -> int:
        if s is None or top[0] <= 0:
            return w
        phase = [math.ceil(w * s[k] / top[k] - 1e-9) for k in (0, 1) if top[k] > 0]
        return min(w, max(1, *phase))

    out: dict[str, NodePlacement] = {}
    for r, members in units.items():
        group = f"auto-{r}" if len(members) > 1 else None
        reps = replicas(shares[r])
        for m in members:
            out[m] = NodePlacement("cluster", reps, group)
    for n in auto:
        if n not in out:
            out[n] = NodePlacement("local")
    return {n: out[n] for n in auto}


def apply(manifest: Manifest, chosen: dict[str, NodePlacement]) -> Manifest:
    """The manifest with each auto node placed as ``chosen`` says (validated again)."""
    doc = copy.deepcopy(manifest.raw)
    doc.pop("placement", None)
    for n, nd in doc["nodes"].items():
        spec = manifest.nodes[n]
        if spec.placement != AUTO:
            if isinstance(nd, dict) and "placement" not in nd:
                nd["placement"] = "local"   # the top-level auto no longer applies to it
            continue
        c = chosen[n]
        nd["placement"] = c.placement
        nd.pop("group", None)
        if c.placement == "cluster":
            nd["replicas"] = max(1, math.ceil(c.replicas / spec.shards))   # a sharded map's replicas are per shard
            if c.group is not None:
                nd["group"] = c.group
        else:
            nd.pop("replicas", None)
    return parse_manifest(doc, source=manifest.source)


def resolve(manifest: Manifest, costs: dict[str, NodeCost], workers: int) -> tuple[Manifest, dict[str, NodePlacement]]:
    """(the concrete manifest, the chosen placement of each auto node); the manifest itself and {}
    when it has no auto node."""
    if not auto_nodes(manifest):
        return manifest, {}
    chosen = decide(manifest, costs, workers)
    return apply(manifest, chosen), chosen


def as_record(chosen: dict[str, NodePlacement]) -> dict[str, dict]:
    """The job record's ``chosen`` field: node -> {placement, replicas, group}."""
    return {n: c.as_dict() for n, c in chosen.items()}


def parse_record(raw) -> dict[str, dict]:
    """A job record's ``chosen`` (JSON) back: node -> {placement, replicas, group}, each entry kept
    only if it is one (placement local or cluster, replicas 1..256, group a name or null); {} for
    anything else (anyone who can write Redis can write the record)."""
    import json

    try:
        doc = json.loads(raw) if raw is not None else {}
    except (ValueError, TypeError):
        return {}
    if not isinstance(doc, dict):
        return {}
    out = {}
    for n, d in doc.items():
        if not isinstance(d, dict) or set(d) != {"placement", "replicas", "group"}:
            continue
        p, r, g = d["placement"], d["replicas"], d["group"]
        if p not in ("local", "cluster") or isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= 256:
            continue
        if g is not None and not (isinstance(g, str) and 0 < len(g) <= 80):
            continue
        out[n] = {"placement": p, "replicas": r, "group": g}
    return out
