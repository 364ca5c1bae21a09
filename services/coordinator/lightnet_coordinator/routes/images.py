"""A job's image: float EXR (its AOV layers too) or sRGB PNG, partial while it renders.

Memory per request is bounded: a partial image is built tile by tile from the stored tiles (never
all of them in memory at once), a partial PNG is shrunk to ``PREVIEW_MAX_SIDE`` for the viewer
unless asked otherwise, and every built picture goes through ``ImageBuilds`` (one build per job at
a time, a few in the process, cached until the next tile)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, Response
from fastapi.responses import FileResponse

from lightnet.jobs import images as job_images

from ..deps import Images, Settings, Store
from ..errors import ApiError
from .common import COMMON, ERR, JOB_404, job_or_404

router = APIRouter(tags=["images"])

IMG_RESP = {**COMMON, **JOB_404, 409: {**ERR, "description": "the job was cancelled or failed (no image)"}}
PREVIEW_MAX_SIDE = 1024   # a partial PNG's longer side unless max_side says otherwise


def _check(job: dict, layer: str | None) -> None:
    if job["state"] in ("cancelled", "failed"):  # never an all-black picture for a job that has none
        raise ApiError(409, "conflict", f"job {job['id']}: {job['state']}, it has no image"
                       + (f" ({job['reason']})" if job.get("reason") else ""))
    if layer is not None and layer not in job["layers"]:
        have = ", ".join(job["layers"]) or "none: submit with aovs: true"
        raise ApiError(404, "not_found", f"layer {layer!r}: not in job {job['id']} (layers: {have})")


def _final(data_dir: Path, job: dict):
    got = job_images.read_final(data_dir, job["id"])
    if got is None:
        raise ApiError(409, "conflict", f"job {job['id']}: its image is not in this coordinator's data "
                       "directory (share LIGHTNET_DATA_DIR between coordinators)")
    return got


def _version(job: dict):
    """What a built picture of the job depends on: the tiles finished so far, or done."""
    return "done" if job["state"] == "done" else job["tiles"]["done"]


@router.get("/jobs/{job_id}/image.exr", response_class=Response,
            responses={200: {"content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "float RGB (with aovs: one layer per node); partial while rendering"},
                       **IMG_RESP})
def image_exr(job_id: str, settings: Settings, store: Store, builds: Images,
              layer: Annotated[str | None, Query(max_length=200)] = None):
    job = job_or_404(store, job_id)
    _check(job, layer)
    if job["state"] == "done" and layer is None:
        p = job_images.final_path(settings.data_dir, job_id)
        if p.is_file():
            return FileResponse(p, media_type="image/x-exr")

    def build() -> bytes:
        if job["state"] == "done":
            image, aovs = _final(settings.data_dir, job)
        else:
            image, aovs = job_images.assemble_streamed(store.iter_tiles(job_id), job["width"], job["height"],
                                                       job["layers"])
        return job_images.exr_bytes(aovs[layer] if layer else image, {} if layer else aovs)
    data = builds.get(job_id, (_version(job), "exr", layer, 0.0, None), build)
    return Response(data, media_type="image/x-exr")


@router.get("/jobs/{job_id}/image.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "sRGB; partial while rendering (then at most 1024 pixels on its "
                                            "longer side unless max_side says otherwise)"}, **IMG_RESP})
def image_png(job_id: str, settings: Settings, store: Store, builds: Images,
              layer: Annotated[str | None, Query(max_length=200)] = None,
              exposure: Annotated[float, Query(ge=-20, le=20, allow_inf_nan=False)] = 0.0,
              max_side: Annotated[int | None, Query(ge=16, le=16384, description=(
                  "shrink by an integer factor (block means in linear light) to at most this many pixels "
                  "on the longer side; default: 1024 while the job renders, the full size once done"))] = None):
    job = job_or_404(store, job_id)
    _check(job, layer)
    done = job["state"] == "done"
    side = max_side if max_side is not None else (None if done else PREVIEW_MAX_SIDE)

    def build() -> bytes:
        if done:
            image, aovs = _final(settings.data_dir, job)
            return job_images.png_bytes(aovs[layer] if layer else image, exposure, side)
        return job_images.preview_png(store.iter_tiles(job_id), job["width"], job["height"], layer, exposure, side)
    data = builds.get(job_id, (_version(job), "png", layer, exposure, side), build)
    return Response(data, media_type="image/png", headers={"Cache-Control": "no-store"})
