"""The Python API: ``lightnet.render(scene, network="pathtrace", spp=16)`` -> numpy (H, W, 3).

As Mitsuba's ``mi.render(mi.load_file(...))``: a scene from a file or a dict, a network by preset
name, manifest file or dict, rendered embedded (this process) or on a cluster (``cluster=`` a
Redis URL). ``lightnet render`` goes through the same functions, so the command line and a
notebook draw the same image for the same arguments. Overrides of scene and manifest values
(``defines``, the CLI's ``-D key=value``) are applied to the documents before they are checked,
so a bad value is reported as a bad file value would be, naming its field.

Nothing here imports the cluster layers until ``cluster=`` is given (docs/python-api.md).
"""

from __future__ import annotations

import copy
import logging
import os
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from .documents import read_document
from .errors import ValidationError

if TYPE_CHECKING:  # the heavy layers load only when a function runs
    import numpy as np

    from .network.manifest import Manifest
    from .render.renderer import RenderResult, RenderSettings, TileResult
    from .scene.scene import Scene

log = logging.getLogger("lightnet.scene")
# Scene -> (document, base folder) for scenes made from a dict or overridden: what a cluster stores
# for the workers instead of the file on disk (a Scene is immutable: nothing is added to it).
_DOCUMENTS: "weakref.WeakKeyDictionary[Scene, tuple[dict, Path]]" = weakref.WeakKeyDictionary()
# Scene -> the file it was loaded from unchanged (stored as it is, with the files it reads).
_PATHS: "weakref.WeakKeyDictionary[Scene, Path]" = weakref.WeakKeyDictionary()

# The top-level keys of each document: a define's first segment says which document it changes.
SCENE_KEYS = ("camera", "materials", "shapes", "emitters")
MANIFEST_KEYS = ("network", "nodes", "output", "seed")


def parse_defines(items: list[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``["camera.width=128", "nodes.pt.params.max_depth=4"]`` -> ``{key: value}``; each value is
    read as a YAML scalar or flow value (``4`` an int, ``[1, 0, 0]`` a list, ``on`` a string
    only when quoted), so a define says what a line of the file would. A mapping passes as is."""
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return dict(items)
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            raise ValidationError([f"-D {item!r}: expected key=value (camera.width=128, nodes.NODE.params.PARAM=4)"],
                                  "defines")
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError:
            value = text  # not YAML: the text as a string, checked by the document's own rules
        out[key.strip()] = value
    return out


def split_defines(defines: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Defines by document: (scene's, manifest's), from each key's first segment; a key of neither
    is an error naming both key sets."""
    scene, manifest, bad = {}, {}, []
    for key, value in defines.items():
        head = key.split(".", 1)[0]
        if head in SCENE_KEYS:
            scene[key] = value
        elif head in MANIFEST_KEYS:
            manifest[key] = value
        else:
            bad.append(f"{key}: a define starts with a scene key ({', '.join(SCENE_KEYS)}) "
                       f"or a manifest key ({', '.join(MANIFEST_KEYS)})")
    if bad:
        raise ValidationError(bad, "defines")
    return scene, manifest


def apply_defines(doc: Any, defines: Mapping[str, Any], what: str) -> Any:
    """A deep copy of document ``doc`` with each ``a.b.0.c = value`` set (list items by index; a
    missing last mapping key is added, a missing one on the way is an error naming the key)."""
    doc = copy.deepcopy(doc)
    problems = []
    for key, value in defines.items():
        parts = key.split(".")
        node = doc
        for i, part in enumerate(parts):
            here = ".".join(parts[:i + 1])
            last = i == len(parts) - 1
            if isinstance(node, list):
                if not (part.isdigit() and int(part) < len(node)):
                    problems.append(f"{here}: no item {part!r} (the list has {len(node)} items)")
                    break
                if last:
                    node[int(part)] = value
                else:
                    node = node[int(part)]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                elif part not in node:
                    problems.append(f"{here}: not in the {what} (it has: {', '.join(map(str, node)) or 'nothing'})")
                    break
                else:
                    node = node[part]
            else:
                problems.append(f"{here}: {'.'.join(parts[:i]) or what} is a value, not a mapping or a list")
                break
    if problems:
        raise ValidationError(problems, f"{what} defines")
    return doc


def load_scene(scene: str | os.PathLike | dict, *, base_dir: str | os.PathLike | None = None,
               width: int | None = None, height: int | None = None,
               defines: Mapping[str, Any] | list[str] | None = None) -> Scene:
    """A checked, compiled scene from a file (YAML, JSON, Mitsuba XML) or a scene document (a
    dict, as in docs/scene-format.md; its mesh paths are relative to ``base_dir``, default the
    working folder). ``width``/``height`` and ``defines`` (``{"camera.fov": 45}``) override the
    document's values; ValidationError names the field of any bad value."""
    from .scene.description import parse_scene
    from .scene.readers import read_scene_source
    from .scene.scene import Scene, load_scene as load_scene_path

    values = parse_defines(defines)
    overrides = {**values, **({"camera.width": width} if width is not None else {}),
                 **({"camera.height": height} if height is not None else {})}
    scene_defs, manifest_defs = split_defines(overrides)
    if manifest_defs:
        raise ValidationError([f"{k}: a manifest value; give it to render()" for k in manifest_defs], "defines")
    if isinstance(scene, dict):
        doc, base, source, files, warnings = scene, Path(base_dir or "."), "scene", [], []
    else:
        if not scene_defs:
            compiled = load_scene_path(scene)  # the file as it is: exactly what `lightnet render` loads
            _PATHS[compiled] = Path(scene)     # a cluster stores that file for the workers
            return compiled
        src = read_scene_source(scene)
        doc, base, source, files, warnings = src.doc, src.base_dir, str(scene), src.files, src.warnings
        for w in warnings:
            log.warning("lightnet: warning: %s", w)
    if scene_defs:
        if not isinstance(doc, dict):
            raise ValidationError(["the scene must be a mapping with camera, materials, shapes"], source)
        doc = apply_defines(doc, scene_defs, "scene")
    desc = parse_scene(doc, base.resolve(), source=source)
    desc.extra_files, desc.warnings = list(files), list(warnings)
    compiled = Scene(desc, source=source)
    _DOCUMENTS[compiled] = (doc, base.resolve())
    return compiled


def load_network(network: str | os.PathLike | dict | Manifest = "pathtrace",
                 defines: Mapping[str, Any] | list[str] | None = None) -> Manifest:
    """A checked manifest: a preset name (``direct``, ``pathtrace``, ``gi``, ...), a manifest file,
    a manifest document (a dict, docs/manifest-format.md) or a ``Manifest``; ``defines``
    (``{"nodes.pt.params.max_depth": 4}``) override its values."""
    from .network.manifest import Manifest, load_manifest, parse_manifest
    from .network.presets import preset_path, unknown_preset

    values = parse_defines(defines)
    scene_defs, manifest_defs = split_defines(values)
    if scene_defs:
        raise ValidationError([f"{k}: a scene value; give it to load_scene()" for k in scene_defs], "defines")
    if isinstance(network, Manifest):
        if not manifest_defs:
            return network
        doc, source = network.raw, network.name
    elif isinstance(network, dict):
        doc, source = network, "network"
    else:
        if not manifest_defs:
            return load_manifest(network)
        path = Path(network)
        if not path.exists() and not path.suffix:
            found = preset_path(str(path))
            if found is None:
                raise ValidationError([unknown_preset(str(path))], "network")
            path = found
        doc, source = read_document(path, "manifest"), str(path)
    if manifest_defs:
        if not isinstance(doc, dict):
            raise ValidationError(["a manifest is a mapping with nodes and output"], source)
        doc = apply_defines(doc, manifest_defs, "manifest")
    return parse_manifest(doc, source=source)


def render_result(scene: Scene, manifest: Manifest, settings: RenderSettings, cluster: str | None = None,
                  progress: Callable[[TileResult, int, int], None] | None = None,
                  scene_path: str | os.PathLike | None = None,
                  note: Callable[[str], None] | None = None,
                  setup_progress: Callable[[str, str, int, int], None] | None = None) -> RenderResult:
    """One frame with its timings (``RenderResult``: image, AOVs, phases, counters): embedded, or
    on the cluster at Redis URL ``cluster``. ``scene_path``: the file ``scene`` was loaded from as
    it is (stored for the workers by its files); else the scene's own document is stored.
    ``note(text)``: lines for the person waiting (a node's setup that takes a while);
    ``setup_progress(node, stage, done, total)``: progress inside a node's setup (embedded: photons
    shot, the irradiance cache's rounds, lighting/facade.py NodeContext.progress; on a cluster: the
    replicas' setup tasks done per round, distribution/fanout.py)."""
    import time

    if cluster:
        # The cluster layers load only here: embedded rendering never imports them.
        from .cluster.frames import FrameDispatcher, render_on_cluster, stderr_notice, stderr_status
        from .distribution.options import ClusterOptions

        document = _DOCUMENTS.get(scene)
        scene_path = scene_path if scene_path is not None else _PATHS.get(scene)
        if document is None and scene_path is not None:
            return render_on_cluster(cluster, scene, manifest, settings, Path(scene_path), progress=progress,
                                     setup_progress=setup_progress)
        if document is None:
            raise ValidationError(["on a cluster, give a scene file, a dict, or what lightnet.load_scene "
                                   "returned (the workers need its files)"], "scene")
        coord = FrameDispatcher(cluster, ClusterOptions.from_env(), None, notice=stderr_notice,
                                status=stderr_status if progress else None)
        coord.setup_progress = setup_progress
        t0 = time.perf_counter()
        stored = _store_document(coord, scene, *document)
        upload = time.perf_counter() - t0
        result = coord.render(stored, manifest, settings, progress)
        result.phases["session setup"] = result.phases.get("session setup", 0.0) + upload
        return result
    from .network import build_network
    from .render import Renderer

    network = build_network(manifest, scene, memo=settings.aovs, seed=settings.seed, threads=settings.threads)
    try:
        t1 = time.perf_counter()
        setup_network(network, note, setup_progress)
        t_light = time.perf_counter() - t1
        result = Renderer(scene, network, settings).render(progress=progress)
        result.phases = {"lighting setup": t_light, "render frame": result.seconds}
        return result
    finally:
        network.close()


SLOW_SETUP_S = 0.5   # a node's setup longer than this is announced (shorter ones stay quiet)


def setup_network(network, note: Callable[[str], None] | None = None,
                  setup_progress: Callable[[str, str, int, int], None] | None = None) -> None:
    """``network.setup()``, node by node in the same order with the same calls (so the same
    image), saying which node is being set up when one takes longer than ``SLOW_SETUP_S`` (photon
    shooting, the kd-tree, the irradiance cache's pre-pass) and how long it took: a long setup is
    not a silent wait. ``setup_progress(node, stage, done, total)`` gets what each node reports
    inside its setup (its ``ctx.progress`` while it is set up). Without either it is
    ``network.setup()``."""
    import threading
    import time

    if note is None and setup_progress is None:
        network.setup()
        return
    note = note or (lambda text: None)
    order = network.manifest.order()
    for k, name in enumerate(order, 1):
        ctx = getattr(_unwrapped(network.nodes[name]), "ctx", None)
        if setup_progress is not None and ctx is not None:
            ctx.progress = lambda stage, done, total, name=name: setup_progress(name, stage, done, total)
        what = f"{network.manifest.nodes[name].op} {name!r}"
        state = {"said": False, "done": False}
        lock = threading.Lock()   # the announcement is said before the end, or not at all

        def announce(what=what, k=k, state=state, lock=lock) -> None:
            with lock:
                if not state["done"]:
                    state["said"] = True
                    note(f"setting up {what} (node {k} of {len(order)})...")
        timer = threading.Timer(SLOW_SETUP_S, announce)
        timer.daemon = True
        t = time.perf_counter()
        timer.start()
        try:
            network.nodes[name].setup()
        finally:
            timer.cancel()
            with lock:
                state["done"] = True
            if setup_progress is not None and ctx is not None:
                ctx.progress = None   # reports end with the setup
        network.setup_seconds[name] = time.perf_counter() - t
        if state["said"]:
            note(f"{what} set up in {network.setup_seconds[name]:.1f}s")


def _unwrapped(op):
    """The op a network node wraps (Memo, ThreadSplit...): the one holding the NodeContext."""
    while hasattr(op, "inner"):
        op = op.inner
    return op


def _store_document(coord, scene: Scene, doc: dict, base: Path):
    """A scene given as a document (or overridden) stored for the workers: the document as JSON
    (JSON is YAML: any lightnet scene name reads it) with the files it reads, relative to ``base``."""
    import json

    from .cluster.scenestore import StoredScene, put_files
    from .scene.dependencies import scene_files_used

    files = {}
    for p in scene_files_used(scene.desc):
        try:
            files[p.relative_to(base).as_posix()] = p.read_bytes()
        except ValueError:
            raise ValidationError([f"{p} is outside {base}: only files beside or below the scene travel with it"],
                                  "scene") from None
    main = "scene.json"
    while main in files:
        main = "_" + main
    files[main] = json.dumps(doc).encode()
    coord.reach()
    return StoredScene(put_files(coord.r, files, main), scene)


DEFAULT_SPP = 16  # where neither the caller nor the scene (camera.spp, a Mitsuba sampler) says


def scene_spp(scene: Scene, spp: int | None) -> int:
    """``spp`` where given, else the scene's own default (camera.spp; a Mitsuba XML sampler's
    sample_count), else DEFAULT_SPP."""
    if spp is not None:
        return spp
    own = getattr(getattr(getattr(scene, "desc", None), "camera", None), "spp", None)
    return own if own is not None else DEFAULT_SPP


def render(scene: str | os.PathLike | dict | Scene, network: str | os.PathLike | dict | Manifest = "pathtrace",
           spp: int | None = None, cluster: str | None = None, *, seed: int | None = None, threads: int | None = None,
           tile_size: int = 32, width: int | None = None, height: int | None = None,
           defines: Mapping[str, Any] | list[str] | None = None) -> np.ndarray:
    """Render ``scene`` with ``network`` at ``spp`` samples per pixel (None: the scene's camera.spp,
    else 16); the image as a float64
    numpy array of shape (height, width, 3), linear RGB radiance.

    ``scene``: a scene file, a scene document (dict) or a ``load_scene`` result. ``network``: a
    preset name, a manifest file or document, or a ``Manifest``. ``cluster``: a Redis URL
    (``redis://host:6379/0``) whose ``lightnet serve lightop`` workers run the nodes placed
    ``cluster``; None renders in this process. ``seed`` defaults to the manifest's; ``threads`` to
    every core. ``width``, ``height`` and ``defines`` (``{"camera.fov": 45, "nodes.pt.params.
    max_depth": 4}``) override scene and manifest values. Bad input raises ``LightnetError``
    (``ValidationError`` naming the field)."""
    from .render.renderer import RenderSettings
    from .scene.scene import Scene

    values = parse_defines(defines)
    scene_defs, manifest_defs = split_defines(values)
    path = None if isinstance(scene, (dict, Scene)) else scene
    if not isinstance(scene, Scene):
        scene = load_scene(scene, width=width, height=height, defines=scene_defs)
    elif scene_defs or width is not None or height is not None:
        raise ValidationError(["width, height and scene defines apply to a scene file or dict, "
                               "not to a loaded Scene: give them to load_scene()"], "scene")
    manifest = load_network(network, manifest_defs)
    settings = RenderSettings(spp=_count(scene_spp(scene, spp), "spp", 1 << 20), seed=manifest.seed if seed is None else seed,
                              tile_size=_count(tile_size, "tile_size", 4096),
                              threads=_count(threads or os.cpu_count() or 1, "threads", 1024))
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 1 << 63):
        raise ValidationError([f"seed: must be an integer from 0 to 2^63-1, got {seed!r}"], "render")
    return render_result(scene, manifest, settings, cluster, scene_path=path).image


def _count(v: Any, name: str, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
        raise ValidationError([f"{name}: must be an integer from 1 to {hi}, got {v!r}"], "render")
    return v
