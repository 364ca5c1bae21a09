"""The coordinator's HTTP app: ``create_app(settings)`` -> FastAPI. The routes (``routes/``, one
router per resource) are thin: the job logic is ``lightnet.jobs`` (``submit``, the store, the
runner; shared with the CLI and tests); scenes arrive as content only (``jobs.intake``), never as a
path on this machine. This module keeps what is the app's own: its state, lifespan, middleware,
error answers, the routers' inclusion (the /v1 ones behind the token) and the web viewer."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

import redis
from fastapi import Depends, FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from lightnet.errors import LightnetError
from lightnet.jobs.runner import JobRunner

from . import deps, routes
from .errors import (ApiError, api_error_handler, http_exception_handler, lightnet_error_handler, redis_error_handler,
                     request_validation_handler)
from .auth_middleware import TokenGate
from .limits_middleware import BodyLimit, BodyTimeout, BodyTooLarge, body_timeout_handler, body_too_large_handler
from .settings import AppSettings
from .startup import startup_warnings

STATIC = Path(__file__).resolve().parent / "static"


def create_app(settings: AppSettings | None = None) -> FastAPI:
    """The API app; jobs are driven by a ``JobRunner`` started with the app (unless ``run_jobs`` is off)."""
    settings = settings or AppSettings.from_env()
    st = deps.AppState(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await run_in_threadpool(startup_warnings, st.redis, settings.redis_url)
        if settings.run_jobs:
            st.runner = JobRunner(settings.redis_url, settings.data_dir, settings.concurrency, settings.lease_ms,
                                  settings.options, name=settings.name, render_threads=settings.render_threads,
                                  on_phase=st.metrics.on_phase,
                                  on_done=st.metrics.on_done, limits=settings.limits)
            st.runner.store.observer = st.metrics.observe   # states, tiles: the counters of metrics.py
            st.runner.start()
        st.metrics.start()   # samples the cluster between scrapes (the node counters)
        try:
            yield
        finally:
            await run_in_threadpool(st.metrics.stop)
            if st.runner is not None:
                await run_in_threadpool(st.runner.stop)
            await st.aredis.aclose()

    app = FastAPI(title="lightnet coordinator", version="1.0", generate_unique_id_function=lambda route: route.name,
                  description="Render jobs on a lightnet cluster: scenes, networks, jobs, images, live events, "
                              "cluster state. Guide: docs/http-api.md.", lifespan=lifespan,
                  # Swagger UI and ReDoc load their scripts from a CDN a cluster often cannot reach: the
                  # schema itself (/openapi.json) is what clients and tools read
                  docs_url=None, redoc_url=None)
    app.state.lightnet = st  # what deps.py's dependencies read
    app.add_exception_handler(ApiError, api_error_handler)
    app.add_exception_handler(RequestValidationError, request_validation_handler)
    app.add_exception_handler(StarletteHTTPException, http_exception_handler)
    app.add_exception_handler(BodyTooLarge, body_too_large_handler)
    app.add_exception_handler(BodyTimeout, body_timeout_handler)
    app.add_exception_handler(LightnetError, lightnet_error_handler)
    app.add_exception_handler(redis.RedisError, redis_error_handler)
    app.add_middleware(BodyLimit, limit=settings.limits.max_upload_bytes, body_timeout=settings.body_timeout_s)
    if settings.token:  # added last, so outermost: a request without the token reaches nothing else
        app.add_middleware(TokenGate, token=settings.token)

    token = [Depends(deps.auth)] if settings.token else []
    for router in routes.V1:
        app.include_router(router, prefix="/v1", dependencies=token)
    for router in routes.ROOT:  # health and metrics: for probes and scrapers, without the token
        app.include_router(router)

    # -- the web viewer ------------------------------------------------------------------------------

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", media_type="text/html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")  # shipped with the package (pyproject)
    return app
