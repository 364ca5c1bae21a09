"""Jobs: queued from a request (``lightnet.jobs.submit``), listed (filtered, a page at a time),
looked up, cancelled, requeued, given another priority."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from lightnet import jobs
from lightnet.jobs.store import LIST_LIMIT_DEFAULT, LIST_LIMIT_MAX, NAME_MAX

from .. import models
from ..deps import Runner, Scenes, Settings, Store
from ..errors import ApiError
from .common import COMMON, ERR, JOB_404, LOCATION, job_or_404

router = APIRouter(tags=["jobs"])

JOB_LINKS = {name: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
             for name, op in (("GetJob", "get_job"), ("CancelJob", "cancel_job"), ("ImageExr", "image_exr"),
                              ("ImagePng", "image_png"), ("PatchJob", "patch_job"), ("RequeueJob", "requeue_job"),
                              ("JobLogs", "job_logs"))}


@router.post("/jobs", status_code=202, response_model=models.Job,
             responses={202: {"description": "queued", "headers": LOCATION, "links": JOB_LINKS},
                        **COMMON, 413: {**ERR, "description": "request too large"},
                        408: {**ERR, "description": "the body stopped arriving (LIGHTNET_BODY_TIMEOUT_S)"}},
             summary="Queue a render job")
def post_job(req: models.JobRequest, response: Response, settings: Settings, store: Store, scenes: Scenes,
             runner: Runner):
    # a refusal is a RequestError or LimitError: lightnet_error_handler answers it (422 or 413)
    jid = jobs.submit(store, scenes, settings.limits, **req.model_dump(), render_threads=settings.render_threads,
                      runner=runner)
    response.headers["Location"] = f"/v1/jobs/{jid}"
    return job_or_404(store, jid)


CONFLICT = {409: {**ERR, "description": "the job is not in a state that allows this"}}


@router.get("/jobs", response_model=models.JobList, response_model_exclude_unset=True, responses=COMMON,
            summary="Jobs, newest first, a page at a time")
def list_jobs(request: Request, store: Store, state: Annotated[models.JobState | None, Query()] = None,
              limit: Annotated[int, Query(ge=1, le=LIST_LIMIT_MAX)] = LIST_LIMIT_DEFAULT,
              cursor: Annotated[str | None, Query(max_length=1000, description="a previous page's next_cursor")] = None,
              name: Annotated[str | None, Query(max_length=NAME_MAX,
                                                description="only jobs of this name")] = None):
    # ?meta.KEY=VALUE (any number): a query parameter per metadata key cannot be declared ahead
    meta = {k[5:]: v for k, v in request.query_params.multi_items() if k.startswith("meta.")}
    page, nxt = store.page(state, limit, cursor, name, meta)
    # next_cursor only while there may be more (as Google's nextPageToken): the last page is {"jobs": [...]}
    return {"jobs": page, **({"next_cursor": nxt} if nxt else {})}


@router.get("/jobs/{job_id}", response_model=models.Job, responses={**COMMON, **JOB_404})
def get_job(job_id: str, store: Store):
    return job_or_404(store, job_id)


@router.patch("/jobs/{job_id}", response_model=models.Job, responses={**COMMON, **JOB_404, **CONFLICT},
              summary="Change a queued job's priority (its place in the queue follows)")
def patch_job(job_id: str, patch: models.JobPatch, store: Store):
    job_or_404(store, job_id)
    if not store.set_priority(job_id, patch.priority):
        job = job_or_404(store, job_id)
        raise ApiError(409, "conflict", f"job {job_id}: {job['state']}, only a queued job's priority can change")
    return job_or_404(store, job_id)


@router.post("/jobs/{job_id}/requeue", status_code=202, response_model=models.Job,
             responses={202: {"description": "the new job, queued", "headers": LOCATION, "links": JOB_LINKS},
                        **COMMON, **JOB_404, **CONFLICT},
             summary="Queue a failed or cancelled job again, as a new job")
def requeue_job(job_id: str, response: Response, settings: Settings, store: Store, runner: Runner):
    job = job_or_404(store, job_id)
    jid = store.requeue(job_id, settings.limits)
    if jid is None:
        raise ApiError(409, "conflict", f"job {job_id}: {job['state']}, only a failed or cancelled job can be requeued")
    if runner is not None:
        runner.wake()
    response.headers["Location"] = f"/v1/jobs/{jid}"
    return job_or_404(store, jid)


@router.get("/jobs/{job_id}/logs", response_model=models.JobLogs, responses={**COMMON, **JOB_404},
            summary="The job's warnings and errors, with the coordinator, node and workers where known")
def job_logs(job_id: str, store: Store):
    job_or_404(store, job_id)
    return {"job": job_id, "entries": store.logs(job_id)}


@router.delete("/jobs/{job_id}", response_model=models.Job, responses={**COMMON, **JOB_404},
               summary="Cancel a job (its cluster session ends, workers drop its bundles)")
def cancel_job(job_id: str, store: Store):
    job_or_404(store, job_id)
    store.cancel(job_id)
    return job_or_404(store, job_id)
