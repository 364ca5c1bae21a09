"""Network manifests (YAML): named nodes with an op, params, inputs and a placement; one output.

Format: docs/manifest-format.md. Validation reports unknown ops and params, missing inputs,
cycles and unused nodes, each naming the node and field.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..documents import cut, read_document, shown
from ..errors import ValidationError
from ..lighting.registry import get_op, op_names

log = logging.getLogger("lightnet.network")
PLACEMENTS = {"local", "threads", "cluster", "auto"}   # auto: chosen when a session opens (cluster/auto_placement.py)
MAX_PROBLEMS = 30  # listed in one error; the rest are counted
NODE_KEYS = {"op", "params", "inputs", "placement", "replicas", "threads", "group", "shards"}
SHARDED_OPS = {"photonmap"}   # ops whose state can be split over shards (lighting/photons/shards.py)
MAX_SHARDS = 64


@dataclass
class NodeSpec:
    name: str
    op: str
    params: dict
    inputs: list[str]
    placement: str = "local"
    replicas: int = 1
    threads: int = 1
    group: str | None = None   # collocation group: its nodes share one worker per replica
    # A photon map split over ``shards`` cells (docs/photonmap.md, sharded maps). ``replicas``
    # counts every serving instance: the manifest's replicas per shard times shards, and replica
    # slot i holds shard i % shards, so slots, streams and ready reports need nothing new.
    shards: int = 1

    def shard_of(self, replica: int) -> int:
        """The shard replica slot ``replica`` holds."""
        return replica % self.shards


@dataclass
class Manifest:
    name: str
    output: str
    nodes: dict[str, NodeSpec]
    seed: int = 0
    source: str | None = None
    raw: dict = field(default_factory=dict)

    def order(self) -> list[str]:
        """Nodes in dependency order (inputs first)."""
        seen: list[str] = []

        def visit(n: str) -> None:
            if n in seen:
                return
            for i in self.nodes[n].inputs:
                visit(i)
            seen.append(n)
        for n in self.nodes:
            visit(n)
        return seen

    def groups(self) -> dict[str, list[str]]:
        """Collocation groups: group name -> its nodes, in dependency order."""
        out: dict[str, list[str]] = {}
        for n in self.order():
            g = self.nodes[n].group
            if g is not None:
                out.setdefault(g, []).append(n)
        return out

    def group_entries(self, group: str, aovs: bool = False) -> list[str]:
        """The nodes of ``group`` asked from outside it (by a node of another group or none, or as
        the output), in dependency order: only these are reached through Redis. With ``aovs`` the
        renderer asks every node for its layer, so every member is an entry."""
        members = self.groups().get(group, [])
        if aovs:
            return members
        asked = {i for spec in self.nodes.values() if spec.group != group for i in spec.inputs}
        return [n for n in members if n in asked or n == self.output]


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a manifest file; a bare name like ``direct`` finds a preset in networks/."""
    path = Path(path)
    if not path.exists() and not path.suffix:
        from .presets import preset_path, unknown_preset
        found = preset_path(str(path))
        if found is None:
            raise ValidationError([unknown_preset(str(path))], "network")
        path = found
    return parse_manifest(read_document(path, "manifest"), source=str(path))


def parse_manifest(doc: Any, source: str | None = None) -> Manifest:
    probs: list[str] = []
    if not isinstance(doc, dict):
        raise ValidationError(["a manifest is a mapping with nodes and output"], source)
    for k in doc:
        if k not in {"network", "output", "nodes", "seed", "placement"}:
            probs.append(f"{_key(k)}: unknown key (allowed: network, nodes, output, placement, seed)")
    # ``placement: auto`` at the top: every node that names no placement of its own is ``auto``
    default_placement = doc.get("placement", "local")
    if default_placement != "local" and default_placement != "auto":
        probs.append(f"placement: at the top of a manifest only 'auto' (every node without a placement of its "
                     f"own placed automatically), got {shown(default_placement)}")
        default_placement = "local"
    nodes_doc = doc.get("nodes")
    if not isinstance(nodes_doc, dict) or not nodes_doc:
        raise ValidationError(probs + ["nodes: missing or empty (a mapping from node names to nodes)"], source)
    if len(nodes_doc) > MAX_NODES:
        # Requests pass through a chain of nodes by nested calls: keep far from Python's stack limit.
        raise ValidationError(probs + [f"nodes: {len(nodes_doc)} nodes, at most {MAX_NODES}"], source)
    default_name = Path(source).stem if source else "network"
    name = doc.get("network", default_name if _is_name(default_name) else "network")
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
        probs.append(f"network: must be a name of letters, digits, - and _, got {shown(name)}")
        name = "network"
    seed = doc.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < MAX_SEED:
        probs.append(f"seed: must be an integer from 0 to 2^63-1, got {shown(seed)}")
        seed = 0
    nodes: dict[str, NodeSpec] = {}
    for nname, nd in nodes_doc.items():
        if not isinstance(nname, str) or not _is_name(nname):
            probs.append(f"nodes.{_key(nname)}: a node name is a string of letters, digits, - and _, "
                         f"got {type(nname).__name__} {shown(nname)}")
            continue
        spec = _node(nname, nd, probs, default_placement)
        if spec is not None:
            nodes[spec.name] = spec
    output = doc.get("output")
    if output is None:
        probs.append("output: missing (the name of the node whose result the renderer uses)")
    elif not isinstance(output, str):
        probs.append(f"output: expected a node name, got {type(output).__name__} {shown(output)}")
    elif output not in nodes_doc:
        probs.append(f"output: unknown node {shown(output)} (nodes: {cut(', '.join(map(str, nodes_doc)), 120)})")
    for spec in nodes.values():
        for i, inp in enumerate(spec.inputs):
            if inp not in nodes_doc:
                probs.append(f"nodes.{spec.name}.inputs[{i}]: unknown node {shown(inp)}")
    if not probs:
        cyc = _find_cycle(nodes)
        if cyc:
            probs.append("cycle: " + " -> ".join(cyc))
    _check_groups(nodes, probs)
    if not probs and output in nodes:
        used = _reachable(nodes, output)
        for n in nodes:
            if n not in used:
                probs.append(f"nodes.{n}: unused (not reachable from output {output!r})")
    if probs:
        more = len(probs) - MAX_PROBLEMS
        raise ValidationError(probs[:MAX_PROBLEMS] + ([f"... and {more} more problems"] if more > 0 else []), source)
    return Manifest(name, output, nodes, seed, source, doc)


RESERVED_NAMES = {"renderer"}  # the renderer's own random stream is keyed by this name
MAX_SEED = 1 << 63
MAX_NODES = 128


def _is_name(n: str) -> bool:
    return 0 < len(n) <= 64 and n.replace("-", "").replace("_", "").isalnum() and n.isascii()


def _key(k: Any) -> str:
    """A user's key as a path component in messages (any type, any length)."""
    return cut(str(k), 40) if isinstance(k, str) else shown(k, 40)


def _node(name: str, nd: Any, probs: list[str], default_placement: str = "local") -> NodeSpec | None:
    path = f"nodes.{name}"
    if name in RESERVED_NAMES:
        probs.append(f"{path}: the name {name!r} is reserved (it keys the renderer's random stream)")
        return None
    if not isinstance(nd, dict):
        probs.append(f"{path}: expected a mapping with op, params, inputs")
        return None
    for k in nd:
        if k not in NODE_KEYS:
            probs.append(f"{path}.{_key(k)}: unknown key (allowed: {', '.join(sorted(NODE_KEYS))})")
    op = nd.get("op")
    cls = get_op(op) if isinstance(op, str) else None
    if cls is None:
        probs.append(f"{path}.op: unknown op {shown(op)} (known: {', '.join(op_names())})")
        return None
    params = nd.get("params", {}) or {}
    if not isinstance(params, dict):
        probs.append(f"{path}.params: expected a mapping")
        params = {}
    full, bad = cls.resolve_params(params)
    probs.extend(f"{path}.params.{_key(pname)}: {err}" for pname, err in bad)
    inputs = nd.get("inputs", []) or []
    if isinstance(inputs, str):
        inputs = [inputs]
    if not isinstance(inputs, list) or not all(isinstance(i, str) for i in inputs):
        probs.append(f"{path}.inputs: expected a list of node names")
        inputs = []
    lo, hi = cls.INPUTS
    if len(inputs) < lo or (hi is not None and len(inputs) > hi):
        want = f"exactly {lo}" if lo == hi else f"at least {lo}" if hi is None else f"{lo} to {hi}"
        probs.append(f"{path}.inputs: op {op!r} takes {want} input(s), got {len(inputs)}")
    placement = nd.get("placement", default_placement)
    if not isinstance(placement, str) or placement not in PLACEMENTS:
        probs.append(f"{path}.placement: must be one of {sorted(PLACEMENTS)}, got {shown(placement)}")
        placement = "local"
    replicas = nd.get("replicas", 1)
    if not isinstance(replicas, int) or isinstance(replicas, bool) or not 1 <= replicas <= 256:
        probs.append(f"{path}.replicas: must be an integer from 1 to 256, got {shown(replicas)}")
        replicas = 1
    threads = nd.get("threads", 1)
    if not isinstance(threads, int) or isinstance(threads, bool) or not 1 <= threads <= 256:
        probs.append(f"{path}.threads: must be an integer from 1 to 256, got {shown(threads)}")
        threads = 1
    group = nd.get("group")
    if group is not None and not (isinstance(group, str) and _is_name(group)):
        probs.append(f"{path}.group: a group name is a string of letters, digits, - and _ (at most 64), "
                     f"got {type(group).__name__} {shown(group)}")
        group = None
    elif group is not None and placement != "cluster":
        probs.append(f"{path}.group: only nodes placed on the cluster share a worker (placement: cluster), "
                     f"got placement {placement!r}")
        group = None
    shards = _shards(path, nd, op, placement, replicas, group, full, probs)
    return NodeSpec(name, op, full, list(inputs), str(placement), replicas * shards, threads, group, shards)


def _shards(path: str, nd: dict, op: str, placement: str, replicas: int, group: str | None, params: dict,
            probs: list[str]) -> int:
    """The node's ``shards``: an integer from 1 to MAX_SHARDS, on a photon map, with replicas x
    shards within the replicas bound. Placed anywhere but on the cluster it changes nothing (the
    node holds its whole map): said once, as a warning, since the same manifest renders embedded."""
    shards = nd.get("shards", 1)
    if not isinstance(shards, int) or isinstance(shards, bool) or not 1 <= shards <= MAX_SHARDS:
        probs.append(f"{path}.shards: must be an integer from 1 to {MAX_SHARDS}, got {shown(shards)}")
        return 1
    if shards == 1:
        return 1
    if op not in SHARDED_OPS:
        probs.append(f"{path}.shards: only a photonmap node is sharded (its photons split by space), got op {op!r}")
        return 1
    if replicas * shards > 256:
        probs.append(f"{path}.shards: replicas x shards must be at most 256 (each shard has the node's "
                     f"replicas), got {replicas} x {shards}")
        return 1
    if group is not None:
        probs.append(f"{path}.shards: a sharded node cannot be in a collocation group (group {group!r}): "
                     "its shards are served by different workers")
        return 1
    if params.get("precompute"):
        probs.append(f"{path}.shards: not supported with params.precompute: true (the precomputed sites "
                     "are not sharded yet); use shards: 1 or precompute: false")
        return 1
    if placement != "cluster":
        log.warning("%s.shards: %d shards apply only with placement: cluster; placed %r, the node holds its "
                    "whole photon map (the image is the same)", path, shards, placement)
    return shards


def _check_groups(nodes: dict[str, NodeSpec], probs: list[str]) -> None:
    """Every node of a group has the group's replicas: one worker serves replica i of all of them."""
    first: dict[str, NodeSpec] = {}
    for spec in nodes.values():
        if spec.group is None:
            continue
        f = first.setdefault(spec.group, spec)
        if spec.replicas != f.replicas:
            probs.append(f"nodes.{spec.name}.replicas: every node of group {spec.group!r} has the same replicas "
                         f"(one worker serves replica i of all of them): {f.name} has {f.replicas}, "
                         f"{spec.name} has {spec.replicas}")


def _find_cycle(nodes: dict[str, NodeSpec]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in nodes[n].inputs:
            if m not in nodes:
                continue
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if state.get(m) is None:
                c = dfs(m)
                if c:
                    return c
        stack.pop()
        state[n] = 2
        return None
    for n in nodes:
        if n not in state:
            c = dfs(n)
            if c:
                return c
    return None


def _reachable(nodes: dict[str, NodeSpec], root: str) -> set[str]:
    seen = set()
    todo = [root]
    while todo:
        n = todo.pop()
        if n in seen:
            continue
        seen.add(n)
        todo.extend(nodes[n].inputs)
    return seen
