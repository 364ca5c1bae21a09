"""One error shape for every 4xx (``ErrorBody``), from our errors and from request validation."""

from __future__ import annotations

import re
from contextlib import contextmanager
from typing import Iterator

import redis
from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from lightnet.errors import LightnetError, ValidationError
from lightnet.jobs.limits import LimitError
from lightnet.jobs.submit import RequestError

from .models import ErrorBody


_QUOTED_KEY = re.compile(r"""\['[^']*'\]|\["[^"]*"\]""")


class ApiError(Exception):
    def __init__(self, status: int, error: str, message: str, problems: list[dict] | None = None,
                 limit: str | None = None, field: str | None = None, headers: dict | None = None):
        self.status, self.headers = status, headers
        self.body = ErrorBody(error=error, message=message, problems=problems or [], limit=limit, field=field)


def invalid(path: str, problem: str, message: str | None = None) -> ApiError:
    """A 422 for one ``problem`` at ``path``; its message is ``message``, by default ``path: problem``."""
    return ApiError(422, "validation", f"{path}: {problem}" if message is None else message,
                    [{"path": path, "message": problem}])


def not_found(what: str, ident: str) -> ApiError:
    return ApiError(404, "not_found", f"{what} {ident!r}: not found")


def split_problem(p: str) -> dict:
    """``"camera.width: must be ..."`` -> path and message (loaders prefix every problem with its path)."""
    head, sep, rest = p.partition(": ")
    if sep and head and " " not in _QUOTED_KEY.sub("", head).strip("'\""):  # files['my mesh.obj'] is a path
        return {"path": head, "message": rest}
    return {"path": "", "message": p}


def from_validation(exc: ValidationError, prefix: str = "") -> ApiError:
    probs = [split_problem(p) for p in exc.problems]
    if prefix:
        probs = [{**p, "path": f"{prefix}.{p['path']}" if p["path"] else prefix} for p in probs]
    n = len(probs)
    what = prefix or (exc.source or "document")
    msg = f"{what}: {probs[0]['path'] + ': ' if n == 1 and probs[0]['path'] else ''}" \
          f"{probs[0]['message'] if n == 1 else f'{n} problems'}"
    return ApiError(422, "validation", msg, probs)


def from_limit(exc: LimitError) -> ApiError:
    """The one answer to a request past a limit: 413 for sizes, 422 for values, naming both."""
    return ApiError(413 if exc.too_large else 422, "limit", str(exc), [{"path": exc.field, "message": str(exc)}],
                    limit=exc.limit, field=exc.field)


@contextmanager
def validation_under(prefix: str) -> Iterator[None]:
    """A ValidationError raised inside answered with every problem's path under ``prefix``; other
    lightnet errors (a LimitError too) reach ``lightnet_error_handler``."""
    try:
        yield
    except ValidationError as exc:
        raise from_validation(exc, prefix) from None


# An answer quotes what it refuses (an id, a name): never more than this of it, so a 20 MB id sent
# in a request does not come back in the 422.
MAX_MESSAGE_CHARS = 2000
MAX_PROBLEMS = 100


def _cut(text: str | None) -> str | None:
    if text is None or len(text) <= MAX_MESSAGE_CHARS:
        return text
    return text[:MAX_MESSAGE_CHARS - 40] + f"... ({len(text) - MAX_MESSAGE_CHARS + 40} characters cut)"


async def api_error_handler(request: Request, exc: ApiError) -> JSONResponse:
    """Every error answer, whichever handler made the ApiError; its texts cut to a bounded size."""
    body = exc.body.model_dump()
    body["message"] = _cut(body["message"])
    body["field"] = _cut(body.get("field"))
    body["problems"] = [{k: _cut(v) if isinstance(v, str) else v for k, v in p.items()}
                        for p in body.get("problems", [])[:MAX_PROBLEMS]]
    return JSONResponse(body, status_code=exc.status, headers=exc.headers)


async def request_validation_handler(request: Request, exc: RequestValidationError) -> JSONResponse:
    probs = []
    for e in exc.errors():
        loc = [str(x) for x in e.get("loc", ()) if x not in ("body",)]
        if loc and loc[0] in ("query", "path", "header"):
            loc = loc[1:]
        probs.append({"path": ".".join(loc), "message": e.get("msg", "invalid")})
    n = len(probs)
    msg = f"{probs[0]['path']}: {probs[0]['message']}" if n == 1 else f"request: {n} problems"
    return await api_error_handler(request, ApiError(422, "validation", msg, probs))


_KINDS = {401: "unauthorized", 404: "not_found", 409: "conflict", 413: "limit", 415: "unsupported"}


async def http_exception_handler(request: Request, exc) -> JSONResponse:
    """Starlette's own errors in our shape; a body that does not parse is a validation error (422)."""
    status = exc.status_code
    if status == 400:  # "There was an error parsing the body": malformed JSON
        return await api_error_handler(request, invalid("body", str(exc.detail), f"body: {exc.detail}"))
    kind = _KINDS.get(status, "not_found" if status < 500 else "conflict")
    return await api_error_handler(request, ApiError(status, kind if status != 405 else "unsupported", str(exc.detail),
                                                     headers=getattr(exc, "headers", None)))


async def lightnet_error_handler(request: Request, exc: LightnetError) -> JSONResponse:
    """A lightnet error that no route turned into a precise answer: still the user's input, never a 500."""
    if isinstance(exc, RequestError):  # a job request's field: its problems under the field's name
        e = from_validation(exc, exc.field)
        if exc.message is not None:
            e.body.message = exc.message
    elif isinstance(exc, ValidationError):
        e = from_validation(exc)
    elif isinstance(exc, LimitError):
        e = from_limit(exc)
    else:
        e = invalid("", str(exc), str(exc))
    return await api_error_handler(request, e)


def redis_full(exc: BaseException) -> bool:
    """Whether a Redis error is Redis refusing a write at its ``maxmemory`` (OOM)."""
    return isinstance(exc, redis.exceptions.OutOfMemoryError) or str(exc).startswith("OOM ")


async def redis_error_handler(request: Request, exc: Exception) -> JSONResponse:
    """503 while Redis does not answer (try again); 507 when it answers that it is full: trying
    again does not help until someone frees memory or raises its maxmemory."""
    if redis_full(exc):
        e = ApiError(507, "full", "Redis is full (it refuses writes at its maxmemory): finished jobs and scenes "
                     "must expire or be deleted, or maxmemory raised, before this can succeed")
    else:
        e = ApiError(503, "unavailable", f"Redis is unavailable ({type(exc).__name__}); try again",
                     headers={"Retry-After": "1"})
    return await api_error_handler(request, e)
