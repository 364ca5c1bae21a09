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


# Redis refuses writes (OOM) once used memory reaches maxmemory under noeviction; just below it a
# job's next tile would be refused: not ready from this fraction on.
FULL_AT = 0.98


@router.get("/readyz", response_model=models.Ready,
            responses={503: {"model": models.Ready,
                             "description": "Redis does not answer (within about 3 s), or is full"}})
def readyz(r: Redis):
    try:
        try:
            mem = r.info("memory")
        except redis.ResponseError:   # INFO not granted: answering is all readiness can tell
            mem = r.ping() and None
    except (redis.RedisError, OSError) as exc:
        return JSONResponse({"status": "unavailable", "reason": f"Redis: {type(exc).__name__}"}, status_code=503)
    full = redis_full_reason(mem)
    if full:
        return JSONResponse({"status": "full", "reason": full}, status_code=503)
    return {"status": "ready", "reason": None}


def redis_full_reason(mem) -> str | None:
    """Why Redis counts as full (its ``INFO memory``), or None."""
    if not isinstance(mem, dict) or "used_memory" not in mem:
        return None  # a Redis Cluster client's per-node answer: not judged here
    try:
        cap, used = int(mem.get("maxmemory") or 0), int(mem["used_memory"])
    except (TypeError, ValueError):
        return None
    policy = str(mem.get("maxmemory_policy", "noeviction"))
    if cap <= 0 or used < FULL_AT * cap:
        return None
    if policy != "noeviction":
        return None  # it evicts instead of refusing (and may lose job records: docs/security.md)
    return (f"Redis: used memory {used} bytes of maxmemory {cap} ({used / cap:.0%}, policy noeviction): "
            "it refuses writes; let finished jobs expire, delete scenes, or raise maxmemory")


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                             "description": "Prometheus text format"}})
def metrics(m: AppMetrics):
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
