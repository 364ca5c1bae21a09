"""Job creation as one call: ``submit(store, scenes, limits, scene=..., network=..., ...)`` -> job id.

Everything between a job request and a queued job happens here, once: the limits on the request,
the network (a preset by name, or an inline manifest), the scene (a stored one, at another
resolution if asked, or an inline document taken in), the memory estimate on that scene, the
placement override, the job record. The HTTP app's ``POST /v1/jobs`` is a thin call of it; so can
be a test or a script, without a web framework.

A refused request raises ``RequestError`` (a ``ValidationError`` naming the request's field, every
problem relative to it), ``LimitError`` (a configured limit), or another ``LightnetError``.
"""

from __future__ import annotations

import json
import re
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, Iterator

from ..errors import RequestError, ValidationError  # RequestError lives in errors.py; importable here as before
from ..network.manifest import Manifest, load_manifest, parse_manifest
from ..network.memory import check_memory
from ..network.presets import preset_path, unknown_preset
from .intake import SceneCache
from .limits import Limits
from .store import PRIORITY_RANGE, JobSpec, JobStore, check_labels, graph

if TYPE_CHECKING:
    from .runner import JobRunner

PLACEMENTS = ("manifest", "cluster")
TILE_SIZE_RANGE = (4, 512)
SEED_RANGE = (0, 2**32 - 1)
# where a memory refusal points: the node parameter that costs the most (network/memory.py's wording)
_MEMORY_PATH = re.compile(r"(nodes\.[^ :]+\.params\.\w+)")


@contextmanager
def _under(field: str) -> Iterator[None]:
    """A ValidationError raised inside becomes a RequestError for ``field`` (LimitError passes)."""
    try:
        yield
    except RequestError:
        raise
    except ValidationError as exc:
        raise RequestError(field, exc.problems) from None


def submit(store: JobStore, scenes: SceneCache, limits: Limits, *, scene: str | dict[str, Any],
           network: str | dict[str, Any] = "direct", spp: int = 16, width: int | None = None,
           height: int | None = None, seed: int | None = None, priority: int = 0, tile_size: int = 32,
           aovs: bool = False, placement: str = "manifest", render_threads: int | None = None,
           memory_limit: int | None = None, runner: JobRunner | None = None, name: str = "",
           metadata: dict[str, str] | None = None) -> str:
    """Queue a render job; returns its id.

    ``scene``: a stored scene's id (``intake``), or an inline scene document (taken in now).
    ``network``: a preset's name, or an inline manifest document. ``width``/``height`` override the
    scene camera's resolution (a derived scene, stored beside it). ``seed`` defaults to the
    manifest's. ``name`` and ``metadata`` (a flat map of strings) label the job for people and
    for the list's filters. ``placement="cluster"`` runs every node of the network on the lightop workers.
    ``render_threads`` and ``memory_limit`` (bytes; default ``LIGHTNET_MAX_MEMORY``) are what the
    memory estimate assumes; ``runner``, a ``JobRunner`` of this process, is woken to take the job
    now (others find it at their next poll). The defaults are the HTTP API's (``JobRequest``).
    """
    _check_request(spp, width, height, seed, priority, tile_size, placement, limits)
    metadata = dict(metadata or {})
    check_labels(name, metadata)
    manifest = _network(network)
    info = _scene(scenes, scene, width, height, limits)
    cam = info["camera"]
    limits.check_resolution(cam["width"], cam["height"])
    _check_memory(manifest, scenes.compiled(info["id"]), render_threads, aovs, memory_limit)
    spec = JobSpec(scene=info["id"], network=manifest.name, manifest=manifest.raw, spp=spp,
                   seed=seed if seed is not None else manifest.seed, width=cam["width"], height=cam["height"],
                   tile_size=tile_size, aovs=aovs, placement=placement, priority=priority,
                   name=name, metadata=metadata)
    with _under("network"):
        # the manifest the job runs, with the placement override applied (JobSpec's rule, which
        # the runner applies too): the nodes the job record shows come from it
        run = spec.parsed_manifest()
    spec.nodes = [{**n, "output": n["name"] == run.output} for n in graph(run)]
    jid = store.create(spec, limits)
    if runner is not None:
        runner.wake()
    return jid


def _check_request(spp: int, width: int | None, height: int | None, seed: int | None, priority: int,
                   tile_size: int, placement: str, limits: Limits) -> None:
    """The request's numbers within their ranges (the HTTP model checks the same first) and limits."""
    def refuse(field: str, problem: str) -> None:
        raise RequestError(field, [problem], f"{field}: {problem}")

    if placement not in PLACEMENTS:
        refuse("placement", f"must be one of {', '.join(PLACEMENTS)}, got {placement!r}")
    for field, v, lo, hi in (("spp", spp, 1, None), ("width", width, 1, None), ("height", height, 1, None),
                             ("seed", seed, *SEED_RANGE), ("priority", priority, *PRIORITY_RANGE),
                             ("tile_size", tile_size, *TILE_SIZE_RANGE)):
        if v is None:
            continue
        if not isinstance(v, int) or isinstance(v, bool):
            refuse(field, f"must be an integer, got {v!r}")
        if v < lo or (hi is not None and v > hi):
            refuse(field, f"must be at least {lo}, got {v}" if hi is None else
                   f"must be between {lo} and {hi}, got {v}")
    limits.check_value("max_spp", "spp", spp)
    for field, v in (("width", width), ("height", height)):
        if v is not None:
            limits.check_value(f"max_{field}", field, v)


def _network(network: str | dict[str, Any]) -> Manifest:
    """The request's network: a preset by name, or an inline manifest."""
    if isinstance(network, str):
        # longer than any file name: no preset (the file system would refuse the lookup: a 500)
        path = preset_path(network) if len(network) <= 200 else None
        if path is None:
            problem = unknown_preset(network if len(network) <= 200 else network[:60] + "...", file_too=False)
            raise RequestError("network", [problem], f"network: {problem}")
        return load_manifest(path)  # a broken preset is this deployment's fault: its own message
    with _under("network"):
        return parse_manifest(network, source="network")


def _scene(scenes: SceneCache, scene: str | dict[str, Any], width: int | None, height: int | None,
           limits: Limits) -> dict:
    """The request's scene info: a stored scene (derived at another resolution if asked), or an
    inline document taken in at the asked resolution."""
    if not isinstance(scene, str):
        with _under("scene"):
            return scenes.intake({"scene.json": json.dumps(scene).encode()}, "scene.json", limits, width, height)
    unknown = RequestError("scene", ["unknown scene id"],
                           f"scene: no stored scene with id {scene!r} (POST /v1/scenes first)")
    info = scenes.info(scene)
    if info is None:
        raise unknown
    cam = info["camera"]
    if (width or cam["width"]) == cam["width"] and (height or cam["height"]) == cam["height"]:
        return info
    with _under("scene"):
        try:
            return scenes.derive(scene, limits, width, height)
        except KeyError:  # Redis lost it since scenes.info
            raise unknown from None


def _check_memory(manifest: Manifest, scene, render_threads: int | None, aovs: bool, limit: int | None) -> None:
    """The network's memory estimate on this scene (at the job's resolution) now, as the render's
    own build_network would make it: a refusal naming the node and parameter instead of a job
    that is accepted and fails in setup."""
    try:
        check_memory(manifest, scene, threads=render_threads, aovs=aovs, limit=limit)
    except ValidationError as exc:
        msg = exc.problems[0] if exc.problems else str(exc)
        where = _MEMORY_PATH.search(msg)
        raise RequestError("network", [f"{where.group(1)}: {msg}" if where else msg], f"network: {msg}") from None
