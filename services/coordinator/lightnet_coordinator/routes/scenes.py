"""Scenes: stored by content (JSON, YAML, or multipart with their meshes), looked up, the examples."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool

from lightnet.errors import ValidationError
from lightnet.jobs.limits import LimitError, Limits

from .. import models
from ..deps import ExampleScenes, Scenes, Settings
from ..errors import from_validation, invalid, not_found, validation_under
from ..limits_middleware import BodyTooLarge
from .common import COMMON, ERR, LOCATION, UNSUPPORTED, YAML_TYPES, content_type, unsupported

router = APIRouter(tags=["scenes"])

SCENE_BODY = {"requestBody": {"required": True, "description": "the scene document (JSON or YAML), or "
                              "multipart: part `scene` with the scene file, parts `files` with its meshes "
                              "(filename = the path the scene uses)",
                              "content": {
    "application/json": {"schema": {"type": "object", "additionalProperties": True}, "example": models.EXAMPLE_SCENE},
    "application/yaml": {"schema": {"type": "string"}},
    "multipart/form-data": {"schema": {"type": "object", "required": ["scene"], "properties": {
        "scene": {"type": "string", "format": "binary"},
        "files": {"type": "array", "items": {"type": "string", "format": "binary"}}}}}}}}


@router.post("/scenes", status_code=201, response_model=models.SceneInfo, openapi_extra=SCENE_BODY,
             responses={201: {"description": "stored", "headers": LOCATION, "links": {"GetScene": {
                 "operationId": "get_scene", "parameters": {"scene_id": "$response.body#/id"}}}},
                        **COMMON, 413: {**ERR, "description": "upload or scene too large"}, **UNSUPPORTED,
                        408: {**ERR, "description": "the body stopped arriving (LIGHTNET_BODY_TIMEOUT_S)"}},
             summary="Store a scene (JSON, YAML, or multipart with its meshes)")
async def post_scene(request: Request, response: Response, settings: Settings, scenes: Scenes):
    ctype = content_type(request)
    if ctype == "multipart/form-data":
        files, main = await _multipart(request, settings.limits)
    elif ctype in ("application/json", *YAML_TYPES):
        main = "scene.json" if ctype == "application/json" else "scene.yaml"
        files = {main: await request.body()}
    else:
        raise unsupported(ctype, "application/json, application/yaml or multipart/form-data")

    def take_in() -> dict:
        with validation_under("scene"):
            return scenes.intake(files, main, settings.limits)

    info = await run_in_threadpool(take_in)
    response.headers["Location"] = f"/v1/scenes/{info['id']}"
    return info


async def _multipart(request: Request, lim: Limits) -> tuple[dict[str, bytes], str]:
    """The upload's files by name and the scene file's name: part ``scene``, parts ``files``."""
    try:
        form = await request.form(max_files=lim.max_meshes + 2, max_fields=lim.max_meshes + 2,
                                  max_part_size=lim.max_upload_bytes)
    except BodyTooLarge:  # the body limit (413), not malformed input
        raise
    except Exception as exc:  # noqa: BLE001 - the multipart parser's errors: malformed input
        if "too many" in str(exc).lower():
            raise LimitError("max_meshes", "files", f"files: more than the limit max_meshes = "
                             f"{lim.max_meshes} mesh files") from None
        raise invalid("", str(exc), f"multipart: {exc}") from None
    files, main, twice = {}, None, []
    for key, value in form.multi_items():
        data = await value.read() if hasattr(value, "read") else str(value).encode()
        name = getattr(value, "filename", None)
        if key == "scene":
            if main is not None:
                raise invalid("scene", "more than one scene part")
            main = Path(name).name if name else "scene.yaml"
            name = main
        elif key == "files":
            if not name:
                raise invalid("files", "a part without a filename",
                              "files: every mesh part needs a filename (its path in the scene)")
        else:
            raise invalid(key, "unknown part", f"{key}: unknown part (expected scene and files)")
        if name in files:  # a second part of the same name would silently replace the first
            twice.append(name)
        files[name] = data
    if main is None:
        raise invalid("scene", "missing", "scene: missing (the part with the scene file)")
    if twice:
        raise from_validation(ValidationError(
            [f"files[{n!r}]: " + ("has the scene's name" if n == main else "is uploaded twice")
             for n in dict.fromkeys(twice)], "scene"), "scene")
    return files, main


@router.get("/scenes/{scene_id}", response_model=models.SceneInfo,
            responses={**COMMON, 404: {**ERR, "description": "no stored scene with this id"}})
def get_scene(scene_id: str, scenes: Scenes):
    info = scenes.info(scene_id)
    if info is None:
        raise not_found("scene", scene_id)
    return info


@router.get("/examples", response_model=models.ExampleList, responses=COMMON,
            summary="The example scenes this coordinator ships, already stored")
def get_examples(examples: ExampleScenes):
    return {"examples": examples.list()}
