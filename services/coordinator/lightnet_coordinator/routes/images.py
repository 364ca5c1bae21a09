"""A job's image: float EXR (its AOV layers too) or sRGB PNG, partial while it renders."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, Response
from fastapi.responses import FileResponse

from lightnet.jobs import images as job_images
from lightnet.jobs.store import JobStore

from ..deps import Settings, Store
from ..errors import ApiError
from .common import COMMON, ERR, JOB_404, job_or_404

router = APIRouter(tags=["images"])

IMG_RESP = {**COMMON, **JOB_404, 409: {**ERR, "description": "the job was cancelled or failed (no image)"}}


def _pixels(store: JobStore, data_dir: Path, job: dict, layer: str | None):
    """The job's image (or its AOV ``layer``) and the AOVs that go with it in an EXR."""
    if job["state"] in ("cancelled", "failed"):  # never an all-black picture for a job that has none
        raise ApiError(409, "conflict", f"job {job['id']}: {job['state']}, it has no image"
                       + (f" ({job['reason']})" if job.get("reason") else ""))
    if layer is not None and layer not in job["layers"]:
        have = ", ".join(job["layers"]) or "none: submit with aovs: true"
        raise ApiError(404, "not_found", f"layer {layer!r}: not in job {job['id']} (layers: {have})")
    if job["state"] == "done":
        got = job_images.read_final(data_dir, job["id"])
        if got is None:
            raise ApiError(409, "conflict", f"job {job['id']}: its image is not in this coordinator's data "
                           "directory (share LIGHTNET_DATA_DIR between coordinators)")
        image, aovs = got
    else:
        image, aovs = job_images.assemble(store.tiles(job["id"]), job["width"], job["height"], job["layers"])
    return (aovs[layer] if layer else image), ({} if layer else aovs)


@router.get("/jobs/{job_id}/image.exr", response_class=Response,
            responses={200: {"content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "float RGB (with aovs: one layer per node); partial while rendering"},
                       **IMG_RESP})
def image_exr(job_id: str, settings: Settings, store: Store,
              layer: Annotated[str | None, Query(max_length=200)] = None):
    job = job_or_404(store, job_id)
    if job["state"] == "done" and layer is None:
        p = job_images.final_path(settings.data_dir, job_id)
        if p.is_file():
            return FileResponse(p, media_type="image/x-exr")
    img, aovs = _pixels(store, settings.data_dir, job, layer)
    return Response(job_images.exr_bytes(img, aovs), media_type="image/x-exr")


@router.get("/jobs/{job_id}/image.png", response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "sRGB; partial while rendering"}, **IMG_RESP})
def image_png(job_id: str, settings: Settings, store: Store,
              layer: Annotated[str | None, Query(max_length=200)] = None,
              exposure: Annotated[float, Query(ge=-20, le=20, allow_inf_nan=False)] = 0.0):
    img, _ = _pixels(store, settings.data_dir, job_or_404(store, job_id), layer)
    return Response(job_images.png_bytes(img, exposure), media_type="image/png",
                    headers={"Cache-Control": "no-store"})
