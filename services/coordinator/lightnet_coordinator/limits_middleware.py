"""Refuse request bodies larger than the upload limit before they are read into memory (413)."""

from __future__ import annotations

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


def _answer(limit: int) -> ApiError:
    return from_limit(LimitError("max_upload_bytes", "upload", f"upload: the request body exceeds the limit "
                                 f"max_upload_bytes = {limit} bytes", too_large=True))


async def body_too_large_handler(request: Request, exc: BodyTooLarge) -> JSONResponse:
    """The 413 of a body that passed the limit while a route read it."""
    return await api_error_handler(request, _answer(exc.max_bytes))


class BodyLimit:
    """Pure ASGI middleware: a Content-Length over ``limit`` gets 413 at once; a chunked body is
    counted as it arrives and cut off with 413 when it passes the limit."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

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

        async def counting_receive():
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge(self.limit)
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

    async def _refuse(self, send):
        body = json.dumps(_answer(self.limit).body.model_dump()).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
