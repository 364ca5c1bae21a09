"""A job's live events: Server-Sent Events from its Redis stream, resumable by Last-Event-ID."""

from __future__ import annotations

import json
import re
from contextlib import suppress
from typing import Annotated, AsyncIterator

import redis
import redis.asyncio as aioredis
from fastapi import APIRouter, Header
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from lightnet.distribution.keys import JobKeys
from lightnet.jobs.store import TERMINAL

from ..deps import AsyncRedis, Store
from .common import COMMON, JOB_404, job_or_404

router = APIRouter(tags=["jobs"])
EVENT_ID = re.compile(r"^\d{1,20}-\d{1,20}$")


@router.get("/jobs/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                             "description": "Server-Sent Events: state, attempt, phase, tile (docs/http-api.md)"},
                       **COMMON, **JOB_404})
async def events(job_id: str, store: Store, ar: AsyncRedis,
                 last_event_id: Annotated[str | None, Header(max_length=64)] = None):
    await run_in_threadpool(job_or_404, store, job_id)
    start = last_event_id if last_event_id and EVENT_ID.match(last_event_id) else "0-0"
    return StreamingResponse(_sse(ar, job_id, start), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


async def _sse(ar: aioredis.Redis, job_id: str, last: str) -> AsyncIterator[str]:
    k = JobKeys(job_id)
    quiet = 0.0
    while True:
        try:
            resp = await ar.xread({k.events: last}, count=500, block=1000)
        except (redis.RedisError, OSError) as exc:
            yield f": redis unavailable ({type(exc).__name__}); retry\n\n"
            return
        entries = resp[0][1] if resp else []
        ended = False
        for eid, f in entries:
            last = eid.decode()
            kind = f.get(b"e", b"").decode()
            data = f.get(b"d", b"{}").decode()
            yield f"id: {last}\nevent: {kind}\ndata: {data}\n\n"
            if kind == "state":
                with suppress(ValueError):
                    ended = json.loads(data).get("state") in TERMINAL
        if ended:
            return
        if not entries:
            quiet += 1.0
            state = await ar.hget(k.record, "state")
            if state is None or state.decode() in TERMINAL:
                return  # finished before this client (re)connected past its last event
            if quiet >= 15:
                quiet = 0.0
                yield ": keepalive\n\n"
