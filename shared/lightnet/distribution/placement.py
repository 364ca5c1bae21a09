"""The builder's make_node hook for a cluster: proxies for remote nodes, real ops for the rest.

A process builds only what it needs: starting from its roots (the renderer: the output node; a
worker: the node it hosts, or a group's entry nodes), it follows inputs down to the first
cluster-placed node hosted elsewhere, which becomes a proxy. Nodes it never reaches become
``Unused`` placeholders, so no process sets up an op it does not serve (a renderer never shoots
the photons of a remote photon map).

Collocation: the nodes of a ``group`` are hosted by one worker per replica, so a member asking
another member gets the real op (a plain in-process call, no codec, no Redis), decided here from
the placement alone; only the group's entry nodes are served on streams.

Shards: a hosted photon map with ``shards: k`` (hosting replica slot i) keeps shard i % k of its
map, serves it on the shard's stream from the moment it is built, and reaches the other shards
through ``RemoteShard`` (shard_router.py); it publishes the split plan once built, and a caller's
mux of the node (``ShardMux``) sends each request to a replica of the shard owning its position.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from ..cpuclock import thread_cpu
from ..lighting.bundle import RequestBundle
from ..lighting.facade import LightOp, NodeContext
from ..lighting.photons.shards import Sharding
from ..network.builder import Network, build_network, make_local_node, node_reads
from ..network.manifest import Manifest, NodeSpec
from ..network.wrappers import Wrapper
from .channel import Channel
from .keys import SessionKeys
from .options import ClusterOptions
from .proxy import Mux, RemoteOp
from .shard_router import RemoteShard, ShardHost, ShardMux, publish_plan, read_plan, shard_streams
from .slots import SlotWatch
from .target import StreamTarget

log = logging.getLogger(__name__)


class Unused(LightOp):
    """A node this process has no business computing (reached only through a remote node)."""

    def __init__(self, name: str):
        self.name = name
        self.inputs = []

    def setup(self) -> None:
        pass

    def compute(self, requests: RequestBundle) -> np.ndarray:
        raise RuntimeError(f"node {self.name} is not built in this process")


def _remote(spec: NodeSpec, hosted: set[str]) -> bool:
    """Served by another process: placed on the cluster and not hosted here."""
    return spec.placement == "cluster" and spec.name not in hosted


def needed(manifest: Manifest, roots: list[str], hosted: set[str]) -> set[str]:
    """Nodes reached from ``roots`` without passing through a cluster node hosted elsewhere."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        n = todo.pop()
        if n in seen:
            continue
        seen.add(n)
        spec = manifest.nodes[n]
        if _remote(spec, hosted):
            continue
        todo.extend(spec.inputs)
    return seen


def shared_remote_inputs(manifest: Manifest, need: set[str], hosted: set[str]) -> set[str]:
    """Remote nodes that a node built here asks together with another remote node: a combine asks
    all its inputs with the same bundle, so those bundles are worth storing once (blobs.py)."""
    out: set[str] = set()
    for n in need:
        if _remote(manifest.nodes[n], hosted):
            continue
        ins = [i for i in manifest.nodes[n].inputs if _remote(manifest.nodes[i], hosted)]
        if len(ins) >= 2:
            out.update(ins)
    return out


class Counted(Wrapper):
    """A group member's requests and compute time, counted here because calls between members never
    pass an OpHost (the stats a worker publishes for each member, as for a served replica)."""

    def __init__(self, inner: LightOp):
        super().__init__(inner)
        self.scene = getattr(inner, "scene", None)   # an OpHost checks request ranges against its tables
        self.requests = 0
        self.compute_seconds = 0.0
        self.cpu_seconds = 0.0   # CPU seconds in compute (cpuclock.py), as an OpHost counts them
        self._lock = threading.Lock()

    def compute(self, requests: RequestBundle) -> np.ndarray:
        t, c = time.perf_counter(), thread_cpu()
        try:
            return self.inner.compute(requests)
        finally:
            with self._lock:
                self.requests += len(requests)
                self.compute_seconds += time.perf_counter() - t
                self.cpu_seconds += thread_cpu() - c


class ClusterPlacement:
    """Makes nodes for one process of a session (``hosted``: nodes this process serves itself)."""

    def __init__(self, scene, manifest: Manifest, keys: SessionKeys, channel: Channel, options: ClusterOptions,
                 hosted: set[str] | None = None, roots: list[str] | None = None, embedded_mux: bool = False,
                 gate=None, replica: int | str | None = None, hosts: dict | None = None):
        """``replica``: the replica slot this process holds of its hosted nodes (picks the shard of
        a sharded one); ``hosts``: where the ``ShardHost`` it starts for that shard is put (the
        slot's hosts, stopped with them)."""
        self.scene = scene
        self.manifest = manifest
        self.keys = keys
        self.channel = channel
        self.options = options
        self.hosted = set(hosted or ())
        self.embedded_mux = embedded_mux
        self.gate = gate  # overlap.Gate of the renderer's tile threads, given to every proxy
        self.need = needed(manifest, roots or list(manifest.nodes), self.hosted)
        self.shared_inputs = shared_remote_inputs(manifest, self.need, self.hosted)
        self.proxies: list[LightOp] = []
        self.counted: dict[str, Counted] = {}   # hosted group members, by name
        self.replica = replica
        self.hosts = hosts if hosts is not None else {}

    def make_node(self, spec: NodeSpec, inputs: list[LightOp], ctx: NodeContext) -> LightOp:
        if spec.name not in self.need:
            return Unused(spec.name)
        if _remote(spec, self.hosted):
            op = self.proxy(spec)
            op.gate = self.gate
            self.proxies.append(op)
            return op
        op = make_local_node(self.scene, spec, inputs, ctx)
        if spec.shards > 1 and spec.name in self.hosted and isinstance(self.replica, int):
            self._shard(spec, op)
        if spec.group is not None and spec.name in self.hosted:
            op = self.counted[spec.name] = Counted(op)
        return op

    def _shard(self, spec: NodeSpec, op: LightOp) -> None:
        """Make the hosted op hold shard ``replica % shards`` of its map, reach the others over
        Redis, and serve its own as soon as it is built."""
        while isinstance(op, Wrapper):
            op = op.inner
        name, keys, options, channel = spec.name, self.keys, self.options, self.channel

        def serve(shard) -> None:
            host = ShardHost(channel.r, keys, channel.network, name, shard, channel.caller, threads=spec.threads,
                             idle_ms=options.idle_ms, max_deliveries=options.max_deliveries,
                             max_bytes=options.max_bytes)
            old = self.hosts.pop(f"{name}#shard", None)
            if old is not None:   # set up again (a later round): the new shard replaces the old
                old.stop()
            self.hosts[f"{name}#shard"] = host.start()
            try:   # for the callers' muxes to route by position (an optimisation: never fatal)
                publish_plan(channel.r, keys, channel.network, name, shard.plan)
            except Exception as e:   # noqa: BLE001 - a Redis error or the session's end
                log.warning("shard plan of %s: not published (%s)", name, e)

        op.use_shards(Sharding(spec.shards, spec.shard_of(self.replica),
                               peer=lambda plan, j: RemoteShard(channel, keys, name, j, plan, options.reply_timeout),
                               on_built=serve))

    def proxy(self, spec: NodeSpec) -> LightOp:
        options, keys, name = self.options, self.keys, spec.name
        window = options.window
        pool_window = window * spec.replicas   # one stream for all replicas: room for each of them
        batching = dict(max_requests=options.max_requests, max_wait=options.max_wait)

        # The compact wire: only the fields the node reads; a blob shared with the other remote
        # inputs of a combine carries the union of what they read, so it is still stored once.
        share = name in self.shared_inputs
        reads = node_reads(self.manifest, [name], self.scene)
        fields = node_reads(self.manifest, sorted(self.shared_inputs), self.scene) if share else reads

        def target(stream: str, window: int, **kw) -> StreamTarget:
            return StreamTarget(self.channel, stream, name, window, options.preferred,
                                share=share, reads=reads, fields=fields, **kw)
        if spec.replicas == 1:
            return RemoteOp(name, target(keys.replica(name, 0), window), window=window, **batching)
        if options.mux == "service" and not self.embedded_mux:
            return RemoteOp(name, target(keys.mux_in(name), pool_window), window=pool_window, **batching)
        if options.strategy == "shared":
            return Mux(name, [target(keys.shared(name), pool_window)], "shared", window=window, **batching)
        watch = SlotWatch(self.channel.r, node_slots(keys, spec))
        targets = [target(keys.replica(name, i), window, alive=watch.alive(i)) for i in range(spec.replicas)]
        if spec.shards > 1:
            r, shards = self.channel.r, spec.shards
            return ShardMux(name, targets, shards, lambda: read_plan(r, keys, name, shards, options.max_bytes),
                            options.strategy, window=window, **batching)
        return Mux(name, targets, options.strategy, window=window, **batching)

    def build(self, memo: bool = False, seed: int | None = None) -> Network:
        return build_network(self.manifest, self.scene, memo=memo, make_node=self.make_node, seed=seed)


def cluster_nodes(manifest: Manifest) -> list[NodeSpec]:
    """The nodes the manifest places on the cluster, in dependency order."""
    return [s for s in (manifest.nodes[n] for n in manifest.order()) if s.placement == "cluster"]


def slot_key(keys: SessionKeys, spec: NodeSpec, r: int | str) -> str:
    """The slot key whose holder serves replica ``r`` of the node: a grouped node's replica is its
    group's (one worker holds replica r of every member); a mux service's slot is the node's own."""
    if spec.group is not None and r != "mux":
        return keys.group_slot(spec.group, int(r))
    return keys.slot(spec.name, r)


def node_slots(keys: SessionKeys, spec: NodeSpec) -> list[str]:
    """The slot keys of the node's replicas, in replica order."""
    return [slot_key(keys, spec, i) for i in range(spec.replicas)]


def streamed_nodes(manifest: Manifest, aovs: bool = False) -> list[NodeSpec]:
    """The cluster nodes reached through Redis: every ungrouped one and each group's entry nodes.
    A member asked only by members of its own group is never sent a bundle, so it has no streams."""
    entries = {n for g in manifest.groups() for n in manifest.group_entries(g, aovs)}
    return [s for s in cluster_nodes(manifest) if s.group is None or s.name in entries]


def work_streams(keys: SessionKeys, spec: NodeSpec) -> list[str]:
    """Every stream a node's bundles may wait in (created up front by the coordinator)."""
    s = [keys.replica(spec.name, i) for i in range(spec.replicas)] + [keys.shared(spec.name)]
    s += shard_streams(keys, spec.name, spec.shards)
    if spec.replicas > 1:
        s.append(keys.mux_in(spec.name))
    return s
