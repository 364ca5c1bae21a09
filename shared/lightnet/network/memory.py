"""Estimating a network's memory before anything is set up, so runaway parameters fail in
milliseconds with a message naming the node and the parameter instead of allocating for minutes.

The figures are upper-bound estimates of the large arrays each operator holds or builds (photon
maps, setup chunks, per-bundle shadow rays and neighbour lists, irradiance records), calibrated
on the Cornell box: they say "this cannot fit", not how much a render will use. An operator
outside this module may declare its own with a ``memory_estimate(params, scene, rows, threads)``
class method returning ``{param: bytes}``; without one it counts as nothing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import limits
from ..errors import ValidationError
from ..lighting.registry import get_op
from .manifest import Manifest

# Requests per bundle the renderer sends (render.renderer.MAX_PASS_SAMPLES camera samples per pass).
RENDER_ROWS = 65536
_QUERY_BATCH = 8192          # kd-tree queries run in batches of this many rows (kdtree_estimate)
_PHOTON_STORED = 160         # bytes per stored photon: map arrays, kd-tree, the merge's copies
_PHOTON_TRACED = 512         # bytes per photon in flight in a setup chunk
_SHADOW_RAY = 128            # bytes per shadow ray (float32 rays, tmax, contribution, uniforms)
_REQUEST = 600               # bytes per request row of an op's own temporaries
_NEIGHBOUR = 64              # bytes per (row, neighbour) pair of a kd-tree query batch
_RECORD = 400                # bytes per irradiance record (and per prepass point)
_HEMISPHERE_RAY = 400        # bytes per hemisphere ray of a record batch (its bundle and radiance)
_TRIANGLE = 300              # bytes per scene triangle: its arrays and Embree's BVH
PROCESS_BASE = 192 << 20     # the interpreter, numpy, numba's compiled kernels, Embree


@dataclass
class Item:
    node: str
    param: str
    bytes: float
    what: str


def _photonmap(p: dict, scene, rows: int, threads: int) -> list[tuple[str, float, str]]:
    if p.get("map") == "caustic":
        stored = 1.0  # a caustic path ends at its first diffuse hit
    else:
        # Russian roulette by albedo: a photon makes about 1 / (1 - albedo) diffuse hits.
        albedo = float(np.max(scene.materials.albedo, initial=0.0)) if hasattr(scene, "materials") else 0.9
        stored = min(float(p["max_bounces"]), 1.0 / (1.0 - min(albedo, 0.95)))
    chunk = min(p["chunk_size"], p["photons"])
    t = min(threads if not p["setup_threads"] else p["setup_threads"], -(-p["photons"] // chunk))
    return [("photons", p["photons"] * stored * _PHOTON_STORED, f"{p['photons']:.3g} photons"),
            ("chunk_size", chunk * _PHOTON_TRACED * t, f"{t} chunk(s) of {chunk} photons in flight"),
            ("k", min(rows, _QUERY_BATCH) * p["k"] * _NEIGHBOUR * threads, f"k = {p['k']} neighbours per row")]


def _shadow_rays(param: str, per: str) -> Callable:
    """The estimate of an op whose rows each cast ``param`` shadow rays (direct, pathtrace)."""
    return lambda p, scene, rows, threads: [(param, rows * threads * (_REQUEST + _SHADOW_RAY * p[param]),
                                             f"{p[param]} shadow rays per {per}")]


def _irradiance_gradients(p: dict, scene, rows: int, threads: int):
    cam = getattr(scene, "camera", None)
    pixels = cam.width * cam.height if cam is not None else 1 << 20
    t = p["setup_threads"] or threads
    per_record = p["M"] * p["N"]
    batch = max(p["batch_rays"], per_record)
    return [("prepass_spp", pixels * p["prepass_spp"] * _RECORD, f"{p['prepass_spp']} prepass points per pixel"),
            ("batch_rays", batch * _HEMISPHERE_RAY * t, f"{t} batch(es) of {batch} hemisphere rays")]


def _combine(p: dict, scene, rows: int, threads: int):
    return [("weights", rows * threads * 48, "")]


ESTIMATORS: dict[str, Callable] = {
    "photonmap": _photonmap,
    "direct": _shadow_rays("samples", "request"),
    "pathtrace": _shadow_rays("light_samples", "vertex"),
    "irradiance_gradients": _irradiance_gradients,
    "combine": _combine,
}


def input_rows(op: str, params: dict) -> int:
    """Rows per bundle an op sends to its inputs (the renderer's bundle size unless it makes its own)."""
    if op == "irradiance_gradients":
        return max(RENDER_ROWS, params["batch_rays"], params["M"] * params["N"])
    return RENDER_ROWS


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
        fn = ESTIMATORS.get(spec.op)
        if fn is not None:
            parts = fn(spec.params, scene, r, threads)
        else:
            custom = getattr(get_op(spec.op), "memory_estimate", None)
            parts = [(k, v, "") for k, v in (custom(spec.params, scene, r, threads) if custom else {}).items()]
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
