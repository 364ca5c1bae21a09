"""Jobs: queued from a request (``lightnet.jobs.submit``), listed, looked up, cancelled."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from lightnet import jobs

from .. import models
from ..deps import Runner, Scenes, Settings, Store
from .common import COMMON, ERR, JOB_404, LOCATION, job_or_404

router = APIRouter(tags=["jobs"])

JOB_LINKS = {name: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
             for name, op in (("GetJob", "get_job"), ("CancelJob", "cancel_job"), ("ImageExr", "image_exr"),
                              ("ImagePng", "image_png"))}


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


@router.get("/jobs", response_model=models.JobList, responses=COMMON, summary="Jobs, newest first")
def list_jobs(store: Store, state: Annotated[models.JobState | None, Query()] = None,
              limit: Annotated[int, Query(ge=1, le=1000)] = 50):
    return {"jobs": store.list(state, limit)}


@router.get("/jobs/{job_id}", response_model=models.Job, responses={**COMMON, **JOB_404})
def get_job(job_id: str, store: Store):
    return job_or_404(store, job_id)


@router.delete("/jobs/{job_id}", response_model=models.Job, responses={**COMMON, **JOB_404},
               summary="Cancel a job (its cluster session ends, workers drop its bundles)")
def cancel_job(job_id: str, store: Store):
    job_or_404(store, job_id)
    store.cancel(job_id)
    return job_or_404(store, job_id)
