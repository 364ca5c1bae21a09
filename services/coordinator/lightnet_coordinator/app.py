"""The coordinator's HTTP app: ``create_app(settings)`` -> FastAPI. Routes are thin: the job logic
is ``lightnet.jobs.store`` / ``job_runner`` (shared with the CLI and tests); scenes arrive as
content only (``scene_intake``), never as a path on this machine."""

from __future__ import annotations

import hmac
import json
import logging
import re
from contextlib import asynccontextmanager, suppress
from pathlib import Path
from typing import Annotated

import redis
import redis.asyncio as aioredis
from fastapi import APIRouter, Depends, FastAPI, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from lightnet import documents
from lightnet.distribution.keys import JobKeys, scene as scene_key
from lightnet.distribution.link import connect, password_from_env
from lightnet.errors import LightnetError, ValidationError
from lightnet.network.manifest import Manifest, load_manifest, parse_manifest
from lightnet.network.memory import check_memory
from lightnet.network.presets import preset_names, preset_path
from lightnet.jobs import images as job_images
from lightnet.jobs import intake as scene_intake
from lightnet.cluster.stats import ClusterSampler
from lightnet.jobs.runner import JobRunner
from lightnet.jobs.store import TERMINAL, JobSpec, JobStore, graph
from lightnet.jobs.limits import LimitError
from lightnet.scene import Scene, load_scene
from lightnet.cluster.scenestore import fetch_scene
from lightnet.scene.dependencies import scene_files

from . import models
from .errors import (ApiError, api_error_handler, from_validation, http_exception_handler, invalid,
                     lightnet_error_handler, not_found, redis_error_handler, request_validation_handler,
                     validation_under)
from .limits_middleware import BodyLimit, BodyTooLarge, body_too_large_handler
from .metrics import Metrics
from .settings import AppSettings

log = logging.getLogger("lightnet.coordinator.api")
STATIC = Path(__file__).resolve().parent / "static"
YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml")
EVENT_ID = re.compile(r"^\d{1,20}-\d{1,20}$")
ERR = {"model": models.ErrorBody}
COMMON = {401: {**ERR, "description": "missing or wrong bearer token (when LIGHTNET_API_TOKEN is set)"},
          422: {**ERR, "description": "invalid request: every problem with its path, or a limit"},
          503: {**ERR, "description": "Redis is unavailable"}}
JOB_404 = {404: {**ERR, "description": "no job with this id"}}
LOCATION = {"Location": {"description": "the new resource", "schema": {"type": "string"}}}
MEMORY_PATH = re.compile(r"(nodes\.[^ :]+\.params\.\w+)")
JOB_LINKS = {name: {"operationId": op, "parameters": {"job_id": "$response.body#/id"}}
             for name, op in (("GetJob", "get_job"), ("CancelJob", "cancel_job"), ("ImageExr", "image_exr"),
                              ("ImagePng", "image_png"))}

SCENE_BODY = {"requestBody": {"required": True, "description": "the scene document (JSON or YAML), or "
                              "multipart: part `scene` with the scene file, parts `files` with its meshes "
                              "(filename = the path the scene uses)",
                              "content": {
    "application/json": {"schema": {"type": "object", "additionalProperties": True}, "example": models.EXAMPLE_SCENE},
    "application/yaml": {"schema": {"type": "string"}},
    "multipart/form-data": {"schema": {"type": "object", "required": ["scene"], "properties": {
        "scene": {"type": "string", "format": "binary"},
        "files": {"type": "array", "items": {"type": "string", "format": "binary"}}}}}}}}
MANIFEST_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"type": "object", "additionalProperties": True}},
    "application/yaml": {"schema": {"type": "string"}}}}}


class State:
    """What the routes share: Redis clients, the job store, the runner, metrics."""

    def __init__(self, settings: AppSettings):
        self.settings = settings
        self.r = connect(settings.redis_url)
        # the event streams read Redis without a thread each; the same URL and password as connect()
        self.ar = aioredis.from_url(settings.redis_url, password=password_from_env(), socket_connect_timeout=3.0)
        self.store = JobStore(self.r)
        self.sampler = ClusterSampler(self.r)
        self.metrics = Metrics(self.sampler, self.store)
        self.runner: JobRunner | None = None
        self._examples: list[dict] | None = None
        self._scenes: dict[str, dict] = {}
        self._loaded: dict[str, Scene] = {}

    def loaded_scene(self, scene_id: str) -> Scene:
        """Stored scene ``scene_id`` compiled (for the memory estimate at submit time): the one an
        intake kept, else compiled now and kept."""
        scene = self._loaded.get(scene_id)
        if scene is None:
            scene = load_scene(fetch_scene(self.r, scene_id, self.settings.data_dir / "scenes"))
            self.keep_scene(scene_id, scene)
        return scene

    def keep_scene(self, scene_id: str, scene: Scene) -> None:
        """Keep a compiled scene (the last four), a scene id naming its content."""
        # rebound, not mutated: routes run on several threads
        self._loaded = {**dict(list(self._loaded.items())[-3:]), scene_id: scene}

    def scene_info(self, scene_id: str) -> dict | None:
        """``scene_intake.scene_info``, remembered."""
        return self._remember(scene_id, lambda: scene_intake.scene_info(self.r, scene_id))

    def derive(self, scene_id: str, width: int | None, height: int | None) -> dict:
        """``scene_intake.derive``, remembered (same content in, same scene out)."""
        return self._remember(f"{scene_id}@{width}x{height}",
                              lambda: scene_intake.derive(self.r, scene_id, self.settings.limits, width, height,
                                                          self.keep_scene))

    def _remember(self, key: str, make) -> dict | None:
        """``make()``'s scene info, kept under ``key``: a scene id names its content, which never
        changes (only whether Redis still holds the scene, checked every time)."""
        info = self._scenes.get(key)
        if info is not None and self.r.exists(scene_key(info["id"])):
            return info
        info = make()
        if info is not None:
            if len(self._scenes) > 1000:
                self._scenes.clear()
            self._scenes[key] = info
        return info

    def examples(self) -> list[dict]:
        """The shipped example scenes, stored (again, if Redis lost them) and listed."""
        if self._examples is not None and not all(self.r.exists(scene_key(e["scene"])) for e in self._examples):
            self._examples = None
        if self._examples is None:
            out = []
            d = self.settings.examples_dir
            for p in sorted(d.glob("*/scene.yaml")) if d and d.is_dir() else []:
                try:
                    info = scene_intake.intake(self.r, scene_files(p), p.name, self.settings.limits)
                except LightnetError as exc:
                    log.warning("example %s: %s", p, exc)
                    continue
                out.append({"name": p.parent.name, "scene": info["id"], **info["camera"]})
            self._examples = out
        return self._examples


def _network(name: str, m: Manifest) -> dict:
    """A manifest as the API shows it (``models.Network``)."""
    return {"name": name, "output": m.output, "seed": m.seed, "nodes": graph(m)}


def _manifest_from_body(body: bytes, is_json: bool):
    return parse_manifest(documents.parse_document(body, "manifest", "manifest", is_json), "manifest")


def create_app(settings: AppSettings | None = None) -> FastAPI:
    """The API app; jobs are driven by a ``JobRunner`` started with the app (unless ``run_jobs`` is off)."""
    settings = settings or AppSettings.from_env()
    st = State(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.run_jobs:
            st.runner = JobRunner(settings.redis_url, settings.data_dir, settings.concurrency, settings.lease_ms,
                                  settings.options, name=settings.name, render_threads=settings.render_threads,
                                  on_phase=st.metrics.on_phase,
                                  on_done=st.metrics.on_done).start()
        try:
            yield
        finally:
            if st.runner is not None:
                await run_in_threadpool(st.runner.stop)
            await st.ar.aclose()

    app = FastAPI(title="lightnet coordinator", version="1.0", generate_unique_id_function=lambda route: route.name,
                  description="Render jobs on a lightnet cluster: scenes, networks, jobs, images, live events, "
                              "cluster state. Guide: docs/http-api.md.", lifespan=lifespan,
                  # Swagger UI and ReDoc load their scripts from a CDN a cluster often cannot reach: the
                  # schema itself (/openapi.json) is what clients and tools read
                  docs_url=None, redoc_url=None)
    app.state.lightnet = st
    app.add_exception_handler(ApiError, api_error_handler)
    app.add_exception_handler(RequestValidationError, request_validation_handler)
    app.add_exception_handler(StarletteHTTPException, http_exception_handler)
    app.add_exception_handler(BodyTooLarge, body_too_large_handler)
    app.add_exception_handler(LightnetError, lightnet_error_handler)
    app.add_exception_handler(redis.RedisError, redis_error_handler)
    app.add_middleware(BodyLimit, limit=settings.limits.max_upload_bytes)

    bearer = HTTPBearer(auto_error=False)

    def auth(creds: HTTPAuthorizationCredentials | None = Depends(bearer)) -> None:  # noqa: B008
        given = creds.credentials.encode() if creds is not None else b""
        if not hmac.compare_digest(given, settings.token.encode()):
            raise ApiError(401, "unauthorized", "missing or wrong bearer token (Authorization: Bearer <token>)",
                           headers={"WWW-Authenticate": "Bearer"})

    v1 = APIRouter(prefix="/v1", dependencies=[Depends(auth)] if settings.token else [])

    # -- scenes ------------------------------------------------------------------------------------

    @v1.post("/scenes", status_code=201, response_model=models.SceneInfo, tags=["scenes"], openapi_extra=SCENE_BODY,
             responses={201: {"description": "stored", "headers": LOCATION, "links": {"GetScene": {
                 "operationId": "get_scene", "parameters": {"scene_id": "$response.body#/id"}}}},
                        **COMMON, 413: {**ERR, "description": "upload or scene too large"},
                        415: {**ERR, "description": "unsupported content type"}},
             summary="Store a scene (JSON, YAML, or multipart with its meshes)")
    async def post_scene(request: Request, response: Response):
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        lim = settings.limits
        if ctype == "multipart/form-data":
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
        elif ctype in ("application/json", *YAML_TYPES):
            body = await request.body()
            main = "scene.json" if ctype == "application/json" else "scene.yaml"
            files = {main: body}
        else:
            raise ApiError(415, "unsupported", f"content type {ctype or '(none)'!r}: send application/json, "
                           "application/yaml or multipart/form-data")
        info = await run_in_threadpool(_intake, files, main)
        response.headers["Location"] = f"/v1/scenes/{info['id']}"
        return info

    def _intake(files, main, width=None, height=None) -> dict:
        with validation_under("scene"):
            return scene_intake.intake(st.r, files, main, settings.limits, width, height, st.keep_scene)

    @v1.get("/scenes/{scene_id}", response_model=models.SceneInfo, tags=["scenes"],
            responses={**COMMON, 404: {**ERR, "description": "no stored scene with this id"}})
    def get_scene(scene_id: str):
        info = st.scene_info(scene_id)
        if info is None:
            raise not_found("scene", scene_id)
        return info

    @v1.get("/examples", response_model=models.ExampleList, tags=["scenes"], responses=COMMON,
            summary="The example scenes this coordinator ships, already stored")
    def get_examples():
        return {"examples": st.examples()}

    # -- networks ----------------------------------------------------------------------------------

    @v1.get("/networks", response_model=models.NetworkList, tags=["networks"], responses=COMMON)
    def get_networks():
        out = []
        for name in preset_names():
            try:
                m = load_manifest(preset_path(name))
            except LightnetError as exc:
                log.warning("preset %s: %s", name, exc)
                continue
            out.append(_network(name, m))
        return {"networks": out}

    @v1.post("/networks/validate", response_model=models.Network, tags=["networks"], openapi_extra=MANIFEST_BODY,
             responses={**COMMON, 415: {**ERR, "description": "unsupported content type"}})
    async def validate_network(request: Request):
        ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
        body = await request.body()
        if ctype not in ("application/json", *YAML_TYPES):
            raise ApiError(415, "unsupported", f"content type {ctype or '(none)'!r}: send application/json or "
                           "application/yaml")
        # the one document reader: UTF-8, bounded alias expansion and depth, no duplicate keys
        with validation_under(""):
            m = await run_in_threadpool(_manifest_from_body, body, ctype == "application/json")
        return _network(m.name, m)

    # -- jobs --------------------------------------------------------------------------------------

    def _job(job_id: str) -> dict:
        j = st.store.get(job_id)
        if j is None:
            raise not_found("job", job_id)
        return j

    def _create(req: models.JobRequest) -> str:
        lim = settings.limits  # a LimitError is answered by lightnet_error_handler
        lim.check_value("max_spp", "spp", req.spp)
        for f in ("width", "height"):
            v = getattr(req, f)
            if v is not None:
                lim.check_value(f"max_{f}", f, v)
        if isinstance(req.network, str):
            path = preset_path(req.network)
            if path is None:
                names = ", ".join(preset_names())
                raise invalid("network", f"unknown preset {req.network!r} (presets: {names})")
            manifest = load_manifest(path)
        else:
            with validation_under("network"):
                manifest = parse_manifest(req.network, source="network")
        if isinstance(req.scene, str):
            info = st.scene_info(req.scene)
            if info is None:
                raise invalid("scene", "unknown scene id",
                              f"scene: no stored scene with id {req.scene!r} (POST /v1/scenes first)")
            cam = info["camera"]
            if (req.width or cam["width"]) != cam["width"] or (req.height or cam["height"]) != cam["height"]:
                with validation_under("scene"):
                    info = st.derive(req.scene, req.width, req.height)
        else:
            info = _intake({"scene.json": json.dumps(req.scene).encode()}, "scene.json", req.width, req.height)
        lim.check_resolution(info["camera"]["width"], info["camera"]["height"])
        _check_memory(manifest, info["id"], req.aovs)
        nodes = [{**n, "output": n["name"] == manifest.output} for n in graph(manifest)]
        spec = JobSpec(scene=info["id"], network=manifest.name, manifest=manifest.raw, spp=req.spp,
                       seed=req.seed if req.seed is not None else manifest.seed, width=info["camera"]["width"],
                       height=info["camera"]["height"], tile_size=req.tile_size, aovs=req.aovs,
                       placement=req.placement, priority=req.priority, nodes=nodes)
        if req.placement == "cluster":
            spec.nodes = [{**n, "placement": "cluster"} for n in nodes]
        with validation_under("network"):
            spec.parsed_manifest()
            jid = st.store.create(spec, lim)
        if st.runner is not None:
            st.runner.wake()
        return jid

    def _check_memory(manifest: Manifest, scene_id: str, aovs: bool) -> None:
        """The network's memory estimate on this scene (at the job's resolution) now, as the render's
        own build_network would make it: a 422 naming the node and parameter instead of a job that
        is accepted and fails in setup."""
        try:
            check_memory(manifest, st.loaded_scene(scene_id), threads=settings.render_threads, aovs=aovs)
        except ValidationError as exc:
            msg = exc.problems[0] if exc.problems else str(exc)
            where = MEMORY_PATH.search(msg)
            path = f"network.{where.group(1)}" if where else "network"
            raise invalid(path, msg, f"network: {msg}") from None

    @v1.post("/jobs", status_code=202, response_model=models.Job, tags=["jobs"],
             responses={202: {"description": "queued", "headers": LOCATION, "links": JOB_LINKS},
                        **COMMON, 413: {**ERR, "description": "request too large"}},
             summary="Queue a render job")
    def post_job(req: models.JobRequest, response: Response):
        jid = _create(req)
        response.headers["Location"] = f"/v1/jobs/{jid}"
        return _job(jid)

    @v1.get("/jobs", response_model=models.JobList, tags=["jobs"], responses=COMMON, summary="Jobs, newest first")
    def list_jobs(state: Annotated[models.JobState | None, Query()] = None,
                  limit: Annotated[int, Query(ge=1, le=1000)] = 50):
        return {"jobs": st.store.list(state, limit)}

    @v1.get("/jobs/{job_id}", response_model=models.Job, tags=["jobs"], responses={**COMMON, **JOB_404})
    def get_job(job_id: str):
        return _job(job_id)

    @v1.delete("/jobs/{job_id}", response_model=models.Job, tags=["jobs"], responses={**COMMON, **JOB_404},
               summary="Cancel a job (its cluster session ends, workers drop its bundles)")
    def cancel_job(job_id: str):
        _job(job_id)
        st.store.cancel(job_id)
        return _job(job_id)

    def _pixels(job: dict, layer: str | None):
        if job["state"] in ("cancelled", "failed"):  # never an all-black picture for a job that has none
            raise ApiError(409, "conflict", f"job {job['id']}: {job['state']}, it has no image"
                           + (f" ({job['reason']})" if job.get("reason") else ""))
        if layer is not None and layer not in job["layers"]:
            have = ", ".join(job["layers"]) or "none: submit with aovs: true"
            raise ApiError(404, "not_found", f"layer {layer!r}: not in job {job['id']} (layers: {have})")
        if job["state"] == "done":
            got = job_images.read_final(settings.data_dir, job["id"])
            if got is None:
                raise ApiError(409, "conflict", f"job {job['id']}: its image is not in this coordinator's data "
                               "directory (share LIGHTNET_DATA_DIR between coordinators)")
            image, aovs = got
        else:
            image, aovs = job_images.assemble(st.store.tiles(job["id"]), job["width"], job["height"], job["layers"])
        return (aovs[layer] if layer else image), ({} if layer else aovs)

    IMG_RESP = {**COMMON, **JOB_404, 409: {**ERR, "description": "the job was cancelled or failed (no image)"}}

    @v1.get("/jobs/{job_id}/image.exr", tags=["images"], response_class=Response,
            responses={200: {"content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "float RGB (with aovs: one layer per node); partial while rendering"},
                       **IMG_RESP})
    def image_exr(job_id: str, layer: Annotated[str | None, Query(max_length=200)] = None):
        job = _job(job_id)
        if job["state"] == "done" and layer is None:
            p = job_images.final_path(settings.data_dir, job_id)
            if p.is_file():
                return FileResponse(p, media_type="image/x-exr")
        img, aovs = _pixels(job, layer)
        return Response(job_images.exr_bytes(img, aovs), media_type="image/x-exr")

    @v1.get("/jobs/{job_id}/image.png", tags=["images"], response_class=Response,
            responses={200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "sRGB; partial while rendering"}, **IMG_RESP})
    def image_png(job_id: str, layer: Annotated[str | None, Query(max_length=200)] = None,
                  exposure: Annotated[float, Query(ge=-20, le=20, allow_inf_nan=False)] = 0.0):
        img, _ = _pixels(_job(job_id), layer)
        return Response(job_images.png_bytes(img, exposure), media_type="image/png",
                        headers={"Cache-Control": "no-store"})

    @v1.get("/jobs/{job_id}/events", tags=["jobs"], response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                             "description": "Server-Sent Events: state, attempt, phase, tile (docs/http-api.md)"},
                       **COMMON, **JOB_404})
    async def events(job_id: str, last_event_id: Annotated[str | None, Header(max_length=64)] = None):
        await run_in_threadpool(_job, job_id)
        start = last_event_id if last_event_id and EVENT_ID.match(last_event_id) else "0-0"
        return StreamingResponse(_sse(job_id, start), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    async def _sse(job_id: str, last: str):
        k = JobKeys(job_id)
        quiet = 0.0
        while True:
            try:
                resp = await st.ar.xread({k.events: last}, count=500, block=1000)
            except (redis.RedisError, OSError) as exc:
                yield f": redis unavailable ({type(exc).__name__}); retry\n\n"
                return
            entries = resp[0][1] if resp else []
            ended = False
            for eid, f in entries:
                last = eid.decode()
                kind = f.get(b"e", b"").decode()
                data = f.get(b"d", b"{}").decode()
                yield f"id: {last}\nevent: {kind}\ndata: {data}\n\n"
                if kind == "state":
                    with suppress(ValueError):
                        ended = json.loads(data).get("state") in TERMINAL
            if ended:
                return
            if not entries:
                quiet += 1.0
                state = await st.ar.hget(k.record, "state")
                if state is None or state.decode() in TERMINAL:
                    return  # finished before this client (re)connected past its last event
                if quiet >= 15:
                    quiet = 0.0
                    yield ": keepalive\n\n"

    # -- cluster -----------------------------------------------------------------------------------

    @v1.get("/cluster", response_model=models.Cluster, tags=["cluster"], responses=COMMON,
            summary="Live workers, and per session each cluster node's queues and rates")
    def cluster():
        return st.sampler.snapshot()

    app.include_router(v1)

    # -- health, metrics, the web viewer ---------------------------------------------------------

    @app.get("/healthz", response_model=models.Health, tags=["health"])
    def healthz():
        return {"status": "ok"}

    @app.get("/readyz", response_model=models.Ready, tags=["health"],
             responses={503: {"model": models.Ready, "description": "Redis unreachable"}})
    def readyz():
        try:
            st.r.ping()
        except (redis.RedisError, OSError) as exc:
            return JSONResponse({"status": "unavailable", "reason": f"Redis: {type(exc).__name__}"}, status_code=503)
        return {"status": "ready", "reason": None}

    @app.get("/metrics", tags=["health"], response_class=Response,
             responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                              "description": "Prometheus text format"}})
    def metrics():
        return Response(generate_latest(st.metrics.registry), media_type=CONTENT_TYPE_LATEST)

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", media_type="text/html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")  # shipped with the package (pyproject)
    return app
