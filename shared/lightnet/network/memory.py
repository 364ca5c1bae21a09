"""Estimating a network's memory before anything is set up, so runaway parameters fail in
milliseconds with a message naming the node and the parameter instead of allocating for minutes.

The figures are upper-bound estimates of the large arrays each operator holds or builds (photon
maps, setup chunks, per-bundle shadow rays and neighbour lists, irradiance records), calibrated
on the Cornell box: they say "this cannot fit", not how much a render will use. Each op sizes
itself (``LightOp.memory_estimate`` and ``LightOp.input_rows``, class methods beside its code);
this module walks the network with them and adds what is not any op's: the image, the scene's
triangles, the process. An op that declares nothing counts as nothing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .. import limits
from ..errors import ValidationError
from ..lighting.registry import get_op
from .manifest import Manifest

# A sharded photon map's split (lighting/photons/shards.py, Sharding.build) holds every stored photon's
# float32 position and its 32-bit place in the split's permutation at once, on every worker.
SHARD_SPLIT_BYTES = 16

# Requests per bundle the renderer sends (render.renderer.MAX_PASS_SAMPLES camera samples per pass).
RENDER_ROWS = 65536
_TRIANGLE = 300              # bytes per scene triangle: its arrays and Embree's BVH
PROCESS_BASE = 192 << 20     # the interpreter, numpy, numba's compiled kernels, Embree


@dataclass
class Item:
    node: str
    param: str
    bytes: float
    what: str


def op_estimate(op: str, params: dict, scene, rows: int, threads: int) -> list[tuple[str, float, str]]:
    """Op ``op``'s own (param, bytes, what) parts for a node with ``params`` sent ``rows`` rows:
    its ``memory_estimate``, a ``{param: bytes}`` answer (the older plugin protocol) read as parts."""
    custom = getattr(get_op(op), "memory_estimate", None)
    parts = custom(params, scene, rows, threads) if custom is not None else []
    return [(k, v, "") for k, v in parts.items()] if isinstance(parts, dict) else list(parts)


def input_rows(op: str, params: dict) -> int:
    """Rows per bundle an op sends to its inputs (the renderer's bundle size unless it makes its own)."""
    fn = getattr(get_op(op), "input_rows", None)
    return RENDER_ROWS if fn is None else fn(params, RENDER_ROWS)


def _sharded(shards: int, parts: list[tuple[str, float, str]]) -> list[tuple[str, float, str]]:
    """A sharded photon map's parts on one worker: 1/shards of the stored map (a worker keeps one
    shard) and the split's transient over the whole map (docs/photonmap.md, sharded maps)."""
    from ..lighting.photons.photonmap import PHOTON_STORED_BYTES
    out = []
    for param, b, what in parts:
        if param == "photons":
            out.append((param, b / shards, f"{what}, 1/{shards} of them kept per worker"))
            stored = b / PHOTON_STORED_BYTES
            out.append(("photons", stored * SHARD_SPLIT_BYTES,
                        f"the split over {shards} shards: every stored photon's position, transient"))
        else:
            out.append((param, b, what))
    return out


def estimate(manifest: Manifest, scene, threads: int | None = None, aovs: bool = False) -> list[Item]:
    """Every sizeable allocation the network and the frame would make, largest first."""
    threads = max(1, threads or os.cpu_count() or 1)
    rows = {manifest.output: RENDER_ROWS}
    for name in reversed(manifest.order()):  # users before their inputs
        spec = manifest.nodes[name]
        for i in spec.inputs:
            rows[i] = max(rows.get(i, 0), input_rows(spec.op, spec.params))
    items: list[Item] = []
    for name in manifest.order():
        spec = manifest.nodes[name]
        r = rows.get(name, RENDER_ROWS)
        parts = op_estimate(spec.op, spec.params, scene, r, threads)
        if spec.shards > 1 and spec.placement == "cluster":
            parts = _sharded(spec.shards, parts)
        items += [Item(name, param, float(b), what) for param, b, what in parts if b > 0]
    cam = getattr(scene, "camera", None)
    if cam is not None:
        layers = 1 + (len(manifest.nodes) if aovs else 0)
        items.append(Item("", "image", cam.width * cam.height * 24.0 * layers * 2,
                          f"{cam.width}x{cam.height} image, {layers} layer(s)"))
    tris = len(getattr(scene, "triangles", ()))
    items.append(Item("", "triangles", tris * _TRIANGLE, f"{tris} triangles"))
    items.append(Item("", "base", PROCESS_BASE, "the process itself"))
    return sorted(items, key=lambda it: -it.bytes)


def check_memory(manifest: Manifest, scene, threads: int | None = None, aovs: bool = False,
                 limit: int | None = None) -> float:
    """Estimated bytes; ValidationError naming the largest parts when above the limit
    (``LIGHTNET_MAX_MEMORY``, default three quarters of the machine's memory)."""
    cap = limits.memory_limit() if limit is None else limit
    items = estimate(manifest, scene, threads, aovs)
    total = sum(it.bytes for it in items)
    if total <= cap:
        return total
    problems = []
    for it in [it for it in items if it.param != "base"][:3]:
        if it.bytes < 0.1 * total:
            break
        where = (f"nodes.{it.node}.params.{it.param}" if it.node else
                 "camera.width x height (the image)" if it.param == "image" else "the scene's geometry")
        problems.append(f"{where}: about {limits.format_bytes(it.bytes)}" + (f" ({it.what})" if it.what else ""))
    head = (f"the network would need about {limits.format_bytes(total)}, above the "
            f"{limits.format_bytes(cap)} limit (LIGHTNET_MAX_MEMORY)")
    raise ValidationError([head + (": " + "; ".join(problems) if problems else "")], manifest.source)
