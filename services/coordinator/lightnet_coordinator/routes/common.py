"""What several routers share: the documented error answers, content types, the job lookup."""

from __future__ import annotations

from fastapi import Request

from lightnet.jobs.store import JobStore

from .. import models
from ..errors import ApiError, not_found

YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml")
ERR = {"model": models.ErrorBody}
COMMON = {401: {**ERR, "description": "missing or wrong bearer token (when LIGHTNET_API_TOKEN is set)"},
          422: {**ERR, "description": "invalid request: every problem with its path, or a limit"},
          503: {**ERR, "description": "Redis is unavailable (or does not answer within about 3 s)"},
          507: {**ERR, "description": "Redis is full (it refuses writes at its maxmemory)"}}
JOB_404 = {404: {**ERR, "description": "no job with this id"}}
LOCATION = {"Location": {"description": "the new resource", "schema": {"type": "string"}}}
UNSUPPORTED = {415: {**ERR, "description": "unsupported content type"}}


def content_type(request: Request) -> str:
    """The request's media type, lower case, without its parameters."""
    return request.headers.get("content-type", "").split(";")[0].strip().lower()


def unsupported(ctype: str, expected: str) -> ApiError:
    return ApiError(415, "unsupported", f"content type {ctype or '(none)'!r}: send {expected}")


def job_or_404(store: JobStore, job_id: str) -> dict:
    """The job as the API shows it; a 404 if there is none."""
    job = store.get(job_id)
    if job is None:
        raise not_found("job", job_id)
    return job
