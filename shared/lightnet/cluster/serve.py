"""``lightnet serve lightop | mux | renderer``: the cluster's worker processes.

Other packages add services of their own through the ``lightnet.serve`` entry-point group: each
entry is a function ``register(kinds, common)`` that adds a subparser to ``kinds`` (the coordinator,
an HTTP app in ``lightnet_coordinator``, registers ``serve coordinator`` that way), so this library
never imports the layer above it.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import threading
from importlib.metadata import entry_points
from typing import Callable

from .. import logs, settings

ENTRY_POINTS = "lightnet.serve"   # entry-point group of services other packages register


def add_common_arguments(p) -> None:
    """The options every ``lightnet serve`` service takes: Redis, its password, name, network, plugins, logs."""
    p.add_argument("--redis", default=settings.REDIS.get(), help="redis://host:port/db (env LIGHTNET_REDIS); "
                   "rediss:// for TLS; redis+cluster://host:port,host:port for a Redis Cluster. Password: env LIGHTNET_REDIS_PASSWORD or --redis-password-file")
    p.add_argument("--redis-password-file", default=None, metavar="PATH",
                   help="read the Redis password from this file (env LIGHTNET_REDIS_PASSWORD_FILE)")
    p.add_argument("--name", default=None, help="worker id (default: kind-host-pid-random)")
    p.add_argument("--network", default=None, help="serve only sessions of this network name")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import a module first (one that registers extra LightOps)")
    p.add_argument("--log-level", default="WARNING")
    # None: LIGHTNET_LOG_FORMAT (lightnet/settings.py), read in prepare() so a bad value is an error naming it
    p.add_argument("--log-format", default=None, choices=("text", "json"),
                   help="text lines, or one JSON object a line with job, session, node and worker fields "
                        "(env LIGHTNET_LOG_FORMAT; default text)")


def prepare(a) -> None:
    """What every service does first: hide a password given on the command line, read the password
    file, set up logging, import the plugin modules."""
    hide_password_in_argv(a.redis)
    if a.redis_password_file:
        # where every connection of this process (and of its children) reads it
        os.environ[settings.REDIS_PASSWORD_FILE.name] = a.redis_password_file
    if a.log_format is None:   # from the environment: a bad value's error names the variable
        raw = settings.LOG_FORMAT.get()
        if raw.strip().lower() not in logs.FORMATS:
            raise settings.LOG_FORMAT.bad(" or ".join(logs.FORMATS), raw)
        a.log_format = raw
    a.log_format = logs.check_format(a.log_format)
    logs.install(a.log_format, a.log_level, service=a.service)
    for m in a.imports:
        importlib.import_module(m)


def add_commands(sub) -> None:
    """Register ``serve`` with the main CLI's subparsers: the workers here, and every service an
    installed package registers under the ``lightnet.serve`` entry points."""
    serve = sub.add_parser("serve", help="run a cluster service (lightop, mux, renderer, coordinator)")
    kinds = serve.add_subparsers(dest="service", required=True)
    for kind, help_ in (("lightop", "host the LightOps sessions place on the cluster"),
                        ("mux", "multiplex replicated nodes (sessions with mux: service)"),
                        ("renderer", "render tiles of sessions")):
        p = kinds.add_parser(kind, help=help_)
        add_common_arguments(p)
        if kind in ("lightop", "mux"):
            p.add_argument("--nodes", default=None, help="comma-separated node names to serve (default: all)")
        if kind == "renderer":
            p.add_argument("--threads", type=int, default=None, help="tile threads (default: the session's)")
        p.set_defaults(func=_serve_worker)
    for ep in entry_points(group=ENTRY_POINTS):
        try:
            register: Callable = ep.load()
        except ImportError:   # a service whose own dependencies are not installed is not offered
            continue
        register(kinds, add_common_arguments)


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


def _serve_worker(a) -> int:
    prepare(a)
    from ..distribution.link import redact
    from .lightop_worker import LightOpWorker, MuxWorker
    from .renderer_worker import RendererWorker
    kw = dict(name=a.name, network=a.network)
    logs.set_process_fields(worker=a.name)   # the lines of its start-up too, where the name is given
    if a.service == "renderer":
        w = RendererWorker(a.redis, threads=a.threads, **kw)
    else:
        nodes = [n for n in (a.nodes or "").split(",") if n] or None
        w = (LightOpWorker if a.service == "lightop" else MuxWorker)(a.redis, nodes=nodes, **kw)
    if threading.current_thread() is threading.main_thread():
        for s in (signal.SIGTERM, signal.SIGINT):
            signal.signal(s, lambda *_: w.stop())
    logs.set_process_fields(worker=w.id)   # every line of this process names the worker
    logs.announce(f"lightnet serve {a.service}: {w.id} on {redact(a.redis)}", logger=f"lightnet.{a.service}")
    w.run()
    return 0
