"""A job's live events: Server-Sent Events from its Redis stream, resumable by Last-Event-ID."""

from __future__ import annotations

import asyncio
import json
import logging
import re
import time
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
log = logging.getLogger("lightnet.coordinator.events")
EVENT_ID = re.compile(r"^\d{1,20}-\d{1,20}$")


@router.get("/jobs/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                             "description": "Server-Sent Events: state, attempt, phase, tile (docs/http-api.md)"},
                       **COMMON, **JOB_404})
async def events(job_id: str, store: Store, ar: AsyncRedis,
                 last_event_id: Annotated[str | None, Header(max_length=64)] = None):
    await run_in_threadpool(job_or_404, store, job_id)
    start = last_event_id if last_event_id and EVENT_ID.match(last_event_id) else "0-0"
    return StreamingResponse(_logged(_sse(ar, job_id, start), job_id), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


# How long an event stream rides out a Redis that does not answer before it ends with an
# ``unavailable`` event (the client resumes with Last-Event-ID once it is back)
OUTAGE_S = 15.0
GONE = {"reason": "the job's record vanished from Redis (restarted without persistence, or flushed): "
                  "it will not finish"}


def _event(kind: str, data: dict, eid: str | None = None) -> str:
    return (f"id: {eid}\n" if eid else "") + f"event: {kind}\ndata: {json.dumps(data)}\n\n"


async def _logged(events: AsyncIterator[str], job_id: str) -> AsyncIterator[str]:
    """``events`` passed on, and one INFO line naming the job when the client leaves before the
    stream ended. Starlette stops the stream on the client's ``http.disconnect`` (it listens for it
    while streaming), so nothing is written to the closed socket after (no asyncio
    ``socket.send() raised exception.`` lines)."""
    sent = 0
    try:
        async for chunk in events:
            yield chunk
            sent += chunk.count("\n\n")   # every event (and comment) ends with a blank line
    except (asyncio.CancelledError, GeneratorExit):
        log.info("job %s: event stream client left after %d messages", job_id, sent, extra={"job": job_id})
        raise
    finally:
        with suppress(Exception):   # the inner stream's Redis read, if it was waiting on one
            await events.aclose()


async def _sse(ar: aioredis.Redis, job_id: str, last: str) -> AsyncIterator[str]:
    k = JobKeys(job_id)
    quiet = 0.0
    failing_since: float | None = None
    while True:
        try:
            # bounded here as well: a hung Redis (SIGSTOP) must not hold the stream forever
            resp = await asyncio.wait_for(ar.xread({k.events: last}, count=500, block=1000), 4.0)
            state = None if resp else await asyncio.wait_for(ar.hget(k.record, "state"), 3.0)
        except (redis.RedisError, OSError, asyncio.TimeoutError) as exc:
            now = time.monotonic()
            failing_since = failing_since or now
            if now - failing_since > OUTAGE_S:
                yield _event("unavailable", {"reason": f"Redis unavailable for {OUTAGE_S:g} s "
                                                       f"({type(exc).__name__}); reconnect with Last-Event-ID"})
                return
            yield f": redis unavailable ({type(exc).__name__}); retrying\n\n"
            await asyncio.sleep(0.5)
            continue
        failing_since = None
        entries = resp[0][1] if resp else []
        ended = False
        batch = []
        for eid, f in entries:
            last = eid.decode()
            kind = f.get(b"e", b"").decode()
            data = f.get(b"d", b"{}").decode()
            batch.append(f"id: {last}\nevent: {kind}\ndata: {data}\n\n")
            if kind == "state":
                with suppress(ValueError):
                    ended = json.loads(data).get("state") in TERMINAL
        if batch:
            # One write per read of Redis, not one per event: uvicorn's send does not wait on the
            # event loop, so after a client left, up to 500 writes in a row hit the dead socket
            # before asyncio tells the server, each a "socket.send() raised exception." warning.
            yield "".join(batch)
        if ended:
            return
        if not entries:
            quiet += 1.0
            if state is None:
                # the record is gone (it was there when the stream opened): say so, not a silent end
                yield _event("gone", GONE)
                return
            if state.decode() in TERMINAL:
                return  # finished before this client (re)connected past its last event
            if quiet >= 15:
                quiet = 0.0
                yield ": keepalive\n\n"
