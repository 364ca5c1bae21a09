"""``lightnet serve coordinator``: the HTTP API under uvicorn, driving jobs.

Registered with the ``lightnet`` command through the ``lightnet.serve`` entry-point group
(pyproject.toml), so the library below never imports this package.
"""

from __future__ import annotations

import logging
from pathlib import Path


def register(kinds, add_common_arguments) -> None:
    """Add ``coordinator`` to ``lightnet serve``'s subcommands."""
    p = kinds.add_parser("coordinator", help="the HTTP API: render jobs, images, events, cluster state "
                         "(docs/http-api.md)")
    add_common_arguments(p)
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0 in a container)")
    p.add_argument("--port", type=int, default=8000)
    # None: AppSettings.from_env reads LIGHTNET_DATA_DIR (lightnet/settings.py), else its default
    p.add_argument("--data-dir", default=None,
                   help="finished images and the scene cache (env LIGHTNET_DATA_DIR; default ./lightnet-data)")
    p.add_argument("--threads", type=int, default=None,
                   help="tile threads of the in-process renderer per job (env LIGHTNET_RENDER_THREADS; "
                        "default: all cores)")
    p.add_argument("--concurrency", type=int, default=None,
                   help="jobs this coordinator renders at once (env LIGHTNET_MAX_RUNNING; default 2; "
                        "0: serve the API only, other coordinators render)")
    # None: LIGHTNET_ACCESS_LOG (lightnet/settings.py), off by default: a line per request (the
    # viewer polls) drowns the job lines; on, uvicorn's access lines go through the same formatter
    p.add_argument("--access-log", action="store_true", default=None,
                   help="log every HTTP request at INFO (env LIGHTNET_ACCESS_LOG; default off)")
    p.set_defaults(func=serve)


def serve(a) -> int:
    """Run the coordinator until SIGTERM/SIGINT."""
    from lightnet.cluster.serve import prepare
    prepare(a)
    import uvicorn
    from lightnet import logs
    from lightnet import settings as env_settings
    from lightnet.distribution.link import redact

    from . import AppSettings, create_app
    settings = AppSettings.from_env(redis_url=a.redis, data_dir=Path(a.data_dir) if a.data_dir else None,
                                    concurrency=a.concurrency, render_threads=a.threads, name=a.name)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    app = create_app(settings)
    logs.announce(f"lightnet serve coordinator: http://{a.host}:{a.port} on {redact(settings.redis_url)}, data in "
                  f"{settings.data_dir}{', token required' if settings.token else ''}", logger="lightnet.coordinator")
    access = a.access_log if a.access_log is not None else env_settings.ACCESS_LOG.get()
    # asked for, the access lines show at any --log-level (the root logger's level is prepare()'s)
    logging.getLogger("uvicorn.access").setLevel(logging.INFO if access else logging.WARNING)
    # Event streams stay open while their job runs: on SIGTERM give them 5 s, then close them, so the
    # jobs go back to the queue (another coordinator resumes them) instead of the stop hanging.
    # log_config=None, log_level=None: uvicorn keeps the handler and levels prepare() set (text or
    # json lines) instead of its own; its loggers propagate to that handler.
    uvicorn.run(app, host=a.host, port=a.port, log_level=None, access_log=bool(access),
                log_config=None, timeout_graceful_shutdown=5)
    return 0
