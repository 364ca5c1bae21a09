"""Refuse request bodies larger than the upload limit before they are read into memory (413), and
bodies that stop arriving (408: a client that sends half a body and waits holds a connection and
its buffers for nothing)."""

from __future__ import annotations

import asyncio
import json
from contextlib import suppress

from fastapi import Request
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from lightnet.jobs.limits import LimitError

from .errors import ApiError, api_error_handler, from_limit


class BodyTooLarge(HTTPException):
    """A chunked body passed the limit while the app was reading it. An HTTPException, so the body
    parsers (FastAPI's, a route's ``except Exception``) let it through to ``body_too_large_handler``."""

    def __init__(self, limit: int):
        self.max_bytes = limit
        super().__init__(413, _answer(limit).body.message)


class BodyTimeout(HTTPException):
    """No part of the request body arrived for ``seconds``; an HTTPException for the same reason
    as ``BodyTooLarge``."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        super().__init__(408, _slow(seconds).body.message)


def _slow(seconds: float) -> ApiError:
    return ApiError(408, "timeout", f"body: nothing of the request body arrived for {seconds:g} s; send it whole")


async def body_timeout_handler(request: Request, exc: BodyTimeout) -> JSONResponse:
    """The 408 of a body that stopped arriving while a route read it."""
    return await api_error_handler(request, _slow(exc.seconds))


def _answer(limit: int) -> ApiError:
    return from_limit(LimitError("max_upload_bytes", "upload", f"upload: the request body exceeds the limit "
                                 f"max_upload_bytes = {limit} bytes", too_large=True))


async def body_too_large_handler(request: Request, exc: BodyTooLarge) -> JSONResponse:
    """The 413 of a body that passed the limit while a route read it."""
    return await api_error_handler(request, _answer(exc.max_bytes))


class BodyLimit:
    """Pure ASGI middleware: a Content-Length over ``limit`` gets 413 at once; a chunked body is
    counted as it arrives and cut off with 413 when it passes the limit. While the body is still
    arriving, each part must come within ``body_timeout`` seconds (408 otherwise); once it is whole,
    ``receive`` waits as long as the app likes (an event stream listens for the disconnect)."""

    def __init__(self, app, limit: int, body_timeout: float | None = 30.0):
        self.app, self.limit, self.body_timeout = app, limit, body_timeout

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                with suppress(ValueError):
                    if int(v) > self.limit:
                        return await self._refuse(send)
        seen = 0
        started = False
        whole = self.body_timeout is None

        async def counting_receive():
            nonlocal seen, whole
            if whole:
                msg = await receive()
            else:
                try:
                    msg = await asyncio.wait_for(receive(), self.body_timeout)
                except asyncio.TimeoutError:
                    raise BodyTimeout(self.body_timeout) from None
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge(self.limit)
                whole = whole or not msg.get("more_body", False)
            else:
                whole = True
            return msg

        async def tracking_send(msg):
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except BodyTooLarge:  # raised where no handler turned it into the answer
            if not started:
                await self._refuse(send)
        except BodyTimeout as exc:
            if not started:
                await self._send(send, _slow(exc.seconds))

    async def _refuse(self, send):
        await self._send(send, _answer(self.limit))

    @staticmethod
    async def _send(send, err: ApiError):
        body = json.dumps(err.body.model_dump()).encode()
        await send({"type": "http.response.start", "status": err.status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})
