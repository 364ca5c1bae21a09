"""``lightnet serve lightop | mux | renderer | coordinator``: the cluster's processes."""

from __future__ import annotations

import importlib
import logging
import os
import signal
import sys
import threading

DEFAULT_URL = os.environ.get("LIGHTNET_REDIS", "redis://localhost:6379/0")


def add_commands(sub) -> None:
    """Register ``serve`` with the main CLI's subparsers."""
    serve = sub.add_parser("serve", help="run a cluster service (lightop, mux, renderer, coordinator)")
    kinds = serve.add_subparsers(dest="service", required=True)
    for kind, help_ in (("lightop", "host the LightOps sessions place on the cluster"),
                        ("mux", "multiplex replicated nodes (sessions with mux: service)"),
                        ("renderer", "render tiles of sessions"),
                        ("coordinator", "the HTTP API: render jobs, images, events, cluster state (docs/http-api.md)")):
        p = kinds.add_parser(kind, help=help_)
        p.add_argument("--redis", default=DEFAULT_URL, help="redis://host:port/db (env LIGHTNET_REDIS); "
                       "rediss:// for TLS. Password: env LIGHTNET_REDIS_PASSWORD or --redis-password-file")
        p.add_argument("--redis-password-file", default=None, metavar="PATH",
                       help="read the Redis password from this file (env LIGHTNET_REDIS_PASSWORD_FILE)")
        p.add_argument("--name", default=None, help="worker id (default: kind-host-pid-random)")
        p.add_argument("--network", default=None, help="serve only sessions of this network name")
        p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                       help="import a module first (one that registers extra LightOps)")
        p.add_argument("--log-level", default="WARNING")
        if kind in ("lightop", "mux"):
            p.add_argument("--nodes", default=None, help="comma-separated node names to serve (default: all)")
        if kind == "renderer":
            p.add_argument("--threads", type=int, default=None, help="tile threads (default: the session's)")
        if kind == "coordinator":
            p.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0 in a container)")
            p.add_argument("--port", type=int, default=8000)
            p.add_argument("--data-dir", default=os.environ.get("LIGHTNET_DATA_DIR"),
                           help="finished images and the scene cache (env LIGHTNET_DATA_DIR; default ./lightnet-data)")
            p.add_argument("--threads", type=int, default=None,
                           help="tile threads of the in-process renderer per job (env LIGHTNET_RENDER_THREADS; "
                                "default: all cores)")
            p.add_argument("--concurrency", type=int, default=None,
                           help="jobs this coordinator renders at once (env LIGHTNET_MAX_RUNNING; default 2; "
                                "0: serve the API only, other coordinators render)")
        p.set_defaults(func=_serve)


def hide_password_in_argv(url: str) -> None:
    """A password in ``url`` on the command line would show in ``ps`` for the life of the process:
    re-execute this process (same pid) with the URL stripped of it and the password moved to the
    environment (``LIGHTNET_REDIS_PASSWORD``), which only the process's owner can read. Call it
    first thing, before threads start. A URL that came from the environment needs nothing."""
    from ..distribution.link import ENV_PASSWORD, without_password
    stripped, pw = without_password(url)
    argv = getattr(sys, "orig_argv", None)
    if pw is None or not argv:
        return
    new = [x.replace(url, stripped) for x in argv]
    if new == argv:
        return
    sys.stderr.flush()
    os.execve(sys.executable, new, {**os.environ, ENV_PASSWORD: pw})


def _serve(a) -> int:
    hide_password_in_argv(a.redis)
    if a.redis_password_file:
        os.environ["LIGHTNET_REDIS_PASSWORD_FILE"] = a.redis_password_file
    logging.basicConfig(level=a.log_level.upper(), stream=sys.stderr,
                        format=f"%(asctime)s {a.service} %(levelname)s %(message)s")
    for m in a.imports:
        importlib.import_module(m)
    if a.service == "coordinator":
        return _coordinator(a)
    from ..distribution.link import redact
    from .lightop_worker import LightOpWorker, MuxWorker
    from .renderer_worker import RendererWorker
    kw = dict(name=a.name, network=a.network)
    if a.service == "renderer":
        w = RendererWorker(a.redis, threads=a.threads, **kw)
    else:
        nodes = [n for n in (a.nodes or "").split(",") if n] or None
        w = (LightOpWorker if a.service == "lightop" else MuxWorker)(a.redis, nodes=nodes, **kw)
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGTERM, signal.SIGINT):
            signal.signal(s, lambda *_: w.stop())
    print(f"lightnet serve {a.service}: {w.id} on {redact(a.redis)}", file=sys.stderr, flush=True)
    w.run()
    return 0


def _coordinator(a) -> int:
    """The coordinator service: the HTTP API (services/coordinator) under uvicorn, driving jobs."""
    try:
        import uvicorn
        from lightnet_coordinator import AppSettings, create_app
    except ImportError as exc:
        from ..errors import LightnetError
        raise LightnetError(f"the coordinator service needs the lightnet_coordinator package and uvicorn ({exc})") from None
    from pathlib import Path

    from ..distribution.link import redact
    settings = AppSettings.from_env(redis_url=a.redis, data_dir=Path(a.data_dir) if a.data_dir else None,
                                    concurrency=a.concurrency, render_threads=a.threads, name=a.name)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    app = create_app(settings)
    print(f"lightnet serve coordinator: http://{a.host}:{a.port} on {redact(settings.redis_url)}, data in "
          f"{settings.data_dir}{', token required' if settings.token else ''}", file=sys.stderr, flush=True)
    # Event streams stay open while their job runs: on SIGTERM give them 5 s, then close them, so the
    # jobs go back to the queue (another coordinator resumes them) instead of the stop hanging.
    uvicorn.run(app, host=a.host, port=a.port, log_level=a.log_level.lower(), access_log=False,
                timeout_graceful_shutdown=5)
    return 0
