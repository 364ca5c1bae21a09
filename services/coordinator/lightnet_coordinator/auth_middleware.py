"""The bearer token checked before anything else of a request: before its body is read, parsed or
validated. FastAPI resolves a route's body before its dependencies, so ``deps.auth`` alone let an
anonymous client make the app read and parse a 256 MB body (and get a 422 for malformed JSON);
this pure ASGI gate answers 401 from the headers alone, within milliseconds, whatever the body."""

from __future__ import annotations

import hmac
import json


def _unauthorized() -> tuple[dict, bytes]:
    body = json.dumps({"error": "unauthorized", "message": "missing or wrong bearer token "
                       "(Authorization: Bearer <token>)", "problems": [], "limit": None, "field": None}).encode()
    start = {"type": "http.response.start", "status": 401,
             "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                         (b"www-authenticate", b"Bearer"), (b"connection", b"close")]}
    return start, body


class TokenGate:
    """Refuse every request under ``prefix`` whose ``Authorization`` is not ``Bearer <token>``
    (compared in constant time) without reading its body; the connection is closed after the 401,
    so an unread body costs nothing."""

    def __init__(self, app, token: str, prefix: str = "/v1"):
        self.app, self.prefix = app, prefix
        self.want = b"bearer " + token.encode()

    def _allowed(self, scope) -> bool:
        path = scope.get("path", "")
        if path != self.prefix and not path.startswith(self.prefix + "/"):
            return True
        given = next((v for k, v in scope.get("headers", ()) if k == b"authorization"), b"")
        scheme, _, cred = given.partition(b" ")
        # the scheme is case-insensitive (RFC 7235); the token is not
        return hmac.compare_digest(scheme.lower() + b" " + cred.strip(), self.want)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or self._allowed(scope):
            return await self.app(scope, receive, send)
        start, body = _unauthorized()
        await send(start)
        await send({"type": "http.response.body", "body": body})
