"""``lightnet serve lightop | mux | renderer | coordinator``: the cluster's processes."""

from __future__ import annotations

import importlib
import json
import logging
import os
import signal
import sys
import threading

DEFAULT_URL = os.environ.get("LIGHTNET_REDIS", "redis://localhost:6379/0")
JOBS = "ln:jobs"


def add_commands(sub) -> None:
    """Register ``serve`` with the main CLI's subparsers."""
    serve = sub.add_parser("serve", help="run a cluster service (lightop, mux, renderer, coordinator)")
    kinds = serve.add_subparsers(dest="service", required=True)
    for kind, help_ in (("lightop", "host the LightOps sessions place on the cluster"),
                        ("mux", "multiplex replicated nodes (sessions with mux: service)"),
                        ("renderer", "render tiles of sessions"),
                        ("coordinator", "render jobs queued on the ln:jobs stream (minimal)")):
        p = kinds.add_parser(kind, help=help_)
        p.add_argument("--redis", default=DEFAULT_URL, help="redis://host:port/db (env LIGHTNET_REDIS)")
        p.add_argument("--name", default=None, help="worker id (default: kind-host-pid-random)")
        p.add_argument("--network", default=None, help="serve only sessions of this network name")
        p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                       help="import a module first (one that registers extra LightOps)")
        p.add_argument("--log-level", default="WARNING")
        if kind in ("lightop", "mux"):
            p.add_argument("--nodes", default=None, help="comma-separated node names to serve (default: all)")
        if kind == "renderer":
            p.add_argument("--threads", type=int, default=None, help="tile threads (default: the session's)")
        p.set_defaults(func=_serve)


def _serve(a) -> int:
    logging.basicConfig(level=a.log_level.upper(), stream=sys.stderr,
                        format=f"%(asctime)s {a.service} %(levelname)s %(message)s")
    for m in a.imports:
        importlib.import_module(m)
    if a.service == "coordinator":
        return _coordinator(a)
    from .lightop_worker import LightOpWorker, MuxWorker
    from .renderer_worker import RendererWorker
    kw = dict(name=a.name, network=a.network)
    if a.service == "renderer":
        w = RendererWorker(a.redis, threads=a.threads, **kw)
    else:
        nodes = [n for n in (a.nodes or "").split(",") if n] or None
        w = (LightOpWorker if a.service == "lightop" else MuxWorker)(a.redis, nodes=nodes, **kw)
    _stop_on_signals(w.stop)
    print(f"lightnet serve {a.service}: {w.id} on {a.redis}", file=sys.stderr, flush=True)
    w.run()
    return 0


def _stop_on_signals(stop) -> None:
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGTERM, signal.SIGINT):
            signal.signal(s, lambda *_: stop())


def _coordinator(a) -> int:
    """Jobs are JSON entries {scene, network, output, spp?, seed?} on stream ln:jobs; results go to
    ln:job-results. The full HTTP API is a later service; this is the core behind a queue."""
    from pathlib import Path

    import redis

    from ..distribution.keys import GROUP
    from ..distribution.link import Backoff, ConnectionErrors, connect, ensure_group
    from ..errors import LightnetError
    from ..io import write_exr, write_png
    from ..network import load_manifest
    from ..render import RenderSettings
    from ..scene import load_scene
    from .coordinator import Coordinator

    r = connect(a.redis)
    coord = Coordinator(a.redis)
    stop = threading.Event()
    _stop_on_signals(stop.set)
    me = a.name or f"coordinator-{os.getpid()}"
    backoff = Backoff()
    print(f"lightnet serve coordinator on {a.redis}: waiting for jobs on ln:jobs", file=sys.stderr, flush=True)
    while not stop.is_set():
        try:
            # A consumer group: coordinators share the queue; a job a crashed one left stays pending.
            ensure_group(r, JOBS, GROUP)
            resp = r.xreadgroup(GROUP, me, {JOBS: ">"}, count=1, block=500)
            backoff.reset()
        except (ConnectionErrors + (redis.ResponseError,)):
            backoff.sleep(stop)
            continue
        for _, entries in resp or ():
            for eid, f in entries:
                out = {"job": eid}
                try:
                    raw = f.get(b"job", b"{}")
                    if len(raw) > 1 << 16:
                        raise ValueError("job: larger than 64 kB")
                    job = json.loads(raw)
                    if not isinstance(job, dict) or "scene" not in job:
                        raise ValueError("job: expected a JSON object with scene, network, output, spp")
                    scene = load_scene(job["scene"])
                    manifest = load_manifest(job.get("network", "direct"))
                    settings = RenderSettings(spp=int(job.get("spp", 16)), seed=int(job.get("seed", manifest.seed)))
                    res = coord.render(scene, manifest, settings, Path(job["scene"]))
                    path = Path(job.get("output", "out.exr"))
                    (write_png if path.suffix.lower() == ".png" else write_exr)(path, res.image)
                    out.update(status="done", output=str(path), phases=json.dumps(res.phases))
                except (LightnetError, KeyError, ValueError, TypeError, OSError) as exc:
                    out.update(status="failed", error=f"{type(exc).__name__}: {exc}")
                p = r.pipeline(transaction=True)
                p.xadd("ln:job-results", out, maxlen=1000, approximate=True)
                p.xack(JOBS, GROUP, eid)
                p.execute()
    return 0
