"""Turning a manifest into connected LightOp objects.

The builder knows nothing of distribution: a caller that wants some nodes elsewhere passes
``make_node``, which may return any object with the LightOp facade (a proxy, a multiplexer).
"""

from __future__ import annotations

import time
from typing import Callable

from ..documents import cut
from ..errors import ValidationError
from ..lighting.facade import LightOp, NodeContext
from ..lighting.registry import get_op
from .manifest import Manifest, NodeSpec
from .memory import check_memory
from .wrappers import Memo, ThreadSplit

NodeFactory = Callable[[NodeSpec, list[LightOp], NodeContext], LightOp]


def make_local_node(scene, spec: NodeSpec, inputs: list[LightOp], ctx: NodeContext) -> LightOp:
    """The real operator, in this process (``threads: N`` splits bundles over N threads)."""
    try:
        op = get_op(spec.op)(scene, dict(spec.params), inputs, ctx)
    except ValueError as exc:
        # Checks that involve several params (or the scene) live in the op's constructor.
        raise ValidationError([f"nodes.{spec.name}.params: {cut(str(exc), 200)}"]) from None
    if spec.placement == "threads" and spec.threads > 1:
        op = ThreadSplit(op, spec.threads)
    return op


def node_reads(manifest: Manifest, names, scene=None) -> frozenset[str]:
    """The request fields the nodes ``names`` read on ``scene``, from the manifest alone (a caller's
    proxy knows no remote op): each op's ``reads_for(scene)``, and its inputs' where it passes
    requests on (combine)."""
    out: set[str] = set()
    todo, seen = list(names), set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        spec = manifest.nodes[name]
        cls = get_op(spec.op)
        out.update(cls.reads_for(scene))
        if cls.READS_INPUTS:
            todo.extend(spec.inputs)
    return frozenset(out)


class Network:
    """The built network: every node by name and the output node, all behind the LightOp facade."""

    def __init__(self, manifest: Manifest, nodes: dict[str, LightOp]):
        self.manifest = manifest
        self.nodes = nodes
        self.output = nodes[manifest.output]
        self.setup_seconds: dict[str, float] = {}

    def setup(self) -> None:
        """Run every node's setup in dependency order (inputs are ready before their users)."""
        for name in self.manifest.order():
            t = time.perf_counter()
            self.nodes[name].setup()
            self.setup_seconds[name] = time.perf_counter() - t

    def forget(self) -> None:
        """Drop memoized results (called by the renderer after each AOV tile)."""
        for op in self.nodes.values():
            if isinstance(op, Memo):
                op.forget()

    def close(self) -> None:
        for op in self.nodes.values():
            op.close()


def build_network(manifest: Manifest, scene, memo: bool = False, make_node: NodeFactory | None = None,
                  seed: int | None = None, threads: int | None = None) -> Network:
    """Instantiate every node, inputs first; ``memo`` wraps nodes so AOV passes reuse results.

    First the network's memory is estimated (``threads`` rendering at once, default all cores):
    above LIGHTNET_MAX_MEMORY it raises ValidationError naming the node and parameter, before
    any operator is made or set up.
    """
    check_memory(manifest, scene, threads=threads, aovs=memo)
    nodes: dict[str, LightOp] = {}
    for name in manifest.order():
        spec = manifest.nodes[name]
        ctx = NodeContext(name=name, seed=manifest.seed if seed is None else seed)
        inputs = [nodes[i] for i in spec.inputs]
        if make_node is not None:
            op = make_node(spec, inputs, ctx)
        else:
            op = make_local_node(scene, spec, inputs, ctx)
        nodes[name] = Memo(op) if memo else op
    return Network(manifest, nodes)
