"""Health and metrics, outside /v1 and without the token: liveness, readiness (Redis), Prometheus."""

from __future__ import annotations

import redis
from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from .. import models
from ..deps import AppMetrics, Redis

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=models.Health)
def healthz():
    return {"status": "ok"}


@router.get("/readyz", response_model=models.Ready,
            responses={503: {"model": models.Ready, "description": "Redis unreachable"}})
def readyz(r: Redis):
    try:
        r.ping()
    except (redis.RedisError, OSError) as exc:
        return JSONResponse({"status": "unavailable", "reason": f"Redis: {type(exc).__name__}"}, status_code=503)
    return {"status": "ready", "reason": None}


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                             "description": "Prometheus text format"}})
def metrics(m: AppMetrics):
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
