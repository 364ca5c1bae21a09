"""The API's request and response bodies (pydantic), with examples for the OpenAPI schema."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints

from lightnet.jobs.store import (METADATA_KEY_MAX, METADATA_MAX_ENTRIES, METADATA_VALUE_MAX, NAME_MAX,
                                 PRIORITY_RANGE, STATES)
from lightnet.jobs.submit import SEED_RANGE, TILE_SIZE_RANGE

SCENE_ID = "5f2c0d6a0e8b4bb1e8c1a7c3f0a2e1d9c4b7a6f5e4d3c2b1a0f9e8d7c6b5a4f3"
JOB_ID = "j-8c1f0e2a9b3d4c5e"
# A tiny valid scene (the Cornell box's light over its floor, 16x16): the schema's examples submit it.
EXAMPLE_SCENE = {
    "camera": {"fov": 39.3077, "fov_axis": "smaller", "width": 16, "height": 16,
               "to_world": [[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 3.9], [0.0, 0.0, 0.0, 1.0]]},
    "materials": {"white": {"type": "diffuse", "reflectance": [0.885809, 0.698859, 0.666422]}},
    "shapes": [
        {"name": "light", "type": "rectangle", "material": "white",
         "emitter": {"type": "area", "radiance": [18.387, 13.9873, 6.75357]},
         "to_world": [[0.23, 0.0, 0.0, 0.0], [0.0, 0.0, -0.19, 0.99], [0.0, 0.19, 0.0, 0.01], [0.0, 0.0, 0.0, 1.0]]},
        {"name": "floor", "type": "rectangle", "material": "white",
         "to_world": [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]}]}
JobState = Literal[STATES]   # a tuple subscript: Literal["queued", "setup", ...]
MetaKey = Annotated[str, StringConstraints(min_length=1, max_length=METADATA_KEY_MAX)]
MetaValue = Annotated[str, StringConstraints(max_length=METADATA_VALUE_MAX)]
Metadata = dict[MetaKey, MetaValue]


class Problem(BaseModel):
    path: str = Field(description="where in the document (`camera.width`, `nodes.direct.op`, ...); empty for the whole")
    message: str


class ErrorBody(BaseModel):
    """Every 4xx answer."""

    error: Literal["validation", "limit", "not_found", "unauthorized", "conflict", "unsupported", "unavailable",
                   "timeout", "full"]
    message: str
    problems: list[Problem] = []
    limit: str | None = Field(None, description="for `limit`: the limit's name (LIGHTNET_LIMITS key)")
    field: str | None = Field(None, description="for `limit`: the field that went past it")

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"error": "limit", "message": "spp: 100000 exceeds the limit max_spp = 4096", "problems": [],
         "limit": "max_spp", "field": "spp"}]})


class SceneFile(BaseModel):
    name: str
    bytes: int


class Camera(BaseModel):
    width: int
    height: int


class SceneInfo(BaseModel):
    id: str = Field(description="sha256 of the scene and its meshes")
    main: str
    bytes: int
    files: list[SceneFile]
    camera: Camera
    shapes: int
    meshes: int

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"id": SCENE_ID, "main": "scene.yaml", "bytes": 2711, "files": [{"name": "scene.yaml", "bytes": 2711}],
         "camera": {"width": 256, "height": 256}, "shapes": 8, "meshes": 0}]})


class Example(BaseModel):
    name: str
    scene: str
    width: int
    height: int


class ExampleList(BaseModel):
    examples: list[Example]


class NetworkNode(BaseModel):
    name: str
    op: str
    inputs: list[str]
    placement: str
    replicas: int = Field(description="replicas of the node (of each shard, for a sharded photon map)")
    shards: int = Field(1, description="shards of a sharded photon map (1: not sharded); it runs on "
                                       "replicas x shards replica slots")
    params: dict[str, Any]


class Network(BaseModel):
    name: str
    output: str
    seed: int
    nodes: list[NetworkNode]

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"name": "direct", "output": "direct", "seed": 0,
         "nodes": [{"name": "direct", "op": "direct", "inputs": [], "placement": "local", "replicas": 1,
                    "params": {"samples": 1}}]}]})


class NetworkList(BaseModel):
    networks: list[Network]


class JobRequest(BaseModel):
    """A render job: a stored scene (or an inline one) and a network (a preset or an inline manifest)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"scene": EXAMPLE_SCENE, "network": "direct", "spp": 1, "priority": 0},
        {"scene": SCENE_ID, "network": "direct", "spp": 16, "width": 128, "height": 128, "priority": 0}]})

    scene: str | dict[str, Any] = Field(description="a scene id from POST /v1/scenes, or an inline scene document")
    network: str | dict[str, Any] = Field("direct", description="a preset name, or an inline manifest")
    spp: int = Field(16, ge=1, description="samples per pixel (limit max_spp)")
    width: int | None = Field(None, ge=1, description="resolution override (limit max_width)")
    height: int | None = Field(None, ge=1, description="resolution override (limit max_height)")
    # the ranges are the library's (jobs.submit checks the same for a caller without this model)
    seed: int | None = Field(None, ge=SEED_RANGE[0], le=SEED_RANGE[1], description="default: the manifest's")
    priority: int = Field(0, ge=PRIORITY_RANGE[0], le=PRIORITY_RANGE[1],
                          description="higher first; then first come, first served")
    tile_size: int = Field(32, ge=TILE_SIZE_RANGE[0], le=TILE_SIZE_RANGE[1])
    aovs: bool = Field(False, description="keep one layer per network node (for ?layer=)")
    placement: Literal["manifest", "cluster"] = Field(
        "manifest", description="`cluster`: every node of the network runs on the lightop workers")
    name: str = Field("", max_length=NAME_MAX, description="a label, for people and `GET /v1/jobs?name=`")
    metadata: Metadata = Field(default_factory=dict, max_length=METADATA_MAX_ENTRIES,
                               description="a flat map of strings, for `GET /v1/jobs?meta.KEY=VALUE`")


class JobPatch(BaseModel):
    """A change to a queued job."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"priority": 10}]})

    priority: int = Field(ge=PRIORITY_RANGE[0], le=PRIORITY_RANGE[1],
                          description="its new priority; its place among jobs of that priority is its arrival")


class Tiles(BaseModel):
    done: int
    total: int


class Attempt(BaseModel):
    coordinator: str
    started: float
    tiles_todo: int


class NodeCost(BaseModel):
    """A cluster node's cost, measured by its hosts in the job's frame (lightnet.cluster.cost_model)."""

    requests: int = Field(description="requests its replicas served")
    bundles: int = Field(description="bundles they took from their streams (0 for a member asked only in its group)")
    replicas: int = Field(description="replicas that reported")
    cpu_s: float = Field(description="CPU seconds in compute, all replicas (thread CPU time, pool tasks included)")
    cpu_s_per_request: float
    compute_s: float = Field(description="wall seconds in compute, all replicas")
    setup_s: float = Field(description="wall seconds of the slowest replica's setup")
    setup_cpu_s: float = Field(description="CPU seconds of every replica's setup together")
    bytes_in: int = Field(description="request arrays' bytes as the codec framed them")
    bytes_out: int = Field(description="reply arrays' bytes")
    wire_in: int = Field(description="whole request messages' bytes")
    wire_out: int = Field(description="whole reply messages' bytes")
    bytes_in_per_request: float
    bytes_out_per_request: float
    memory_bytes: int = Field(description="the largest replica's resident memory growth over its build and setup")
    source: Literal["measured", "stored"] = Field(
        description="measured: this job's frame; stored: an earlier job's on the same scene and network")


class ChosenPlacement(BaseModel):
    """Where ``placement: auto`` put a node for the job's session (lightnet.cluster.auto_placement)."""

    placement: Literal["local", "cluster"]
    replicas: int = Field(description="replicas on the lightop workers (1 for local)")
    group: str | None = Field(description="the collocation group it shares with its caller, if any")


class JobNode(NetworkNode):
    requests: int = Field(description="requests served by the node's cluster replicas (reported every 0.2 s)")
    chosen: ChosenPlacement | None = Field(None, description="for a placement: auto node, where the job's "
                                                             "session placed it (docs/distribution.md)")
    cost: NodeCost | None = Field(None, description="its measured cost (cluster nodes, once a frame ended; "
                                                      "before that, an earlier job's on the same scene and network)")


class Job(BaseModel):
    id: str
    state: JobState
    reason: str | None
    scene: str
    network: str
    spp: int
    seed: int
    width: int
    height: int
    tile_size: int
    aovs: bool
    placement: str
    priority: int
    created: float
    started: float | None
    finished: float | None
    tiles: Tiles
    phases: dict[str, float]
    nodes: list[JobNode]
    output: str
    layers: list[str]
    attempts: list[Attempt]
    session: str | None
    name: str = ""
    metadata: dict[str, str] = {}
    requeued_from: str | None = Field(None, description="the failed or cancelled job this one is a requeue of")

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"id": JOB_ID, "state": "rendering", "reason": None, "scene": SCENE_ID, "network": "direct", "spp": 16,
         "seed": 0, "width": 128, "height": 128, "tile_size": 32, "aovs": False, "placement": "manifest",
         "priority": 0, "created": 1765800000.12, "started": 1765800000.15, "finished": None,
         "tiles": {"done": 7, "total": 16}, "phases": {"session setup": 0.012, "lighting setup": 0.051},
         "nodes": [{"name": "direct", "op": "direct", "inputs": [], "placement": "local", "replicas": 1,
                    "params": {"samples": 1}, "requests": 0, "cost": None}], "output": "direct", "layers": [],
         "attempts": [{"coordinator": "coordinator-host-1234", "started": 1765800000.15, "tiles_todo": 16}],
         "session": "direct-1a2b3c4d5e"}]})


class LogEntry(BaseModel):
    at: float = Field(description="Unix time")
    level: Literal["warning", "error"]
    message: str
    coordinator: str | None = Field(description="the coordinator process that drove the job then")
    node: str | None = Field(description="the network node the message is about, if any")
    workers: list[str] = Field(description="the workers whose setup reports held that node's replicas (if known)")


class JobLogs(BaseModel):
    job: str
    entries: list[LogEntry]

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"job": JOB_ID, "entries": [
            {"at": 1765800000.2, "level": "warning", "coordinator": "coordinator-host-1234", "node": "pathtrace",
             "message": "node pathtrace: 1 of 2 replicas have a worker; rendering with 1 (start more "
                        "`lightnet serve lightop` workers for all 2)", "workers": ["lightop-host-1-ab12"]},
            {"at": 1765800009.5, "level": "error", "coordinator": "coordinator-host-1234", "node": None,
             "message": "failed: no tile finished for 30s (7/16 done)", "workers": []}]}]})


class JobList(BaseModel):
    jobs: list[Job]
    next_cursor: str | None = Field(None, description="`cursor` of the next page; absent on the last")


class ClusterNode(BaseModel):
    name: str
    op: str
    replicas: int = Field(description="replicas of the node (of each shard, for a sharded photon map)")
    shards: int = Field(1, description="shards of a sharded photon map (1: not sharded)")
    replicas_alive: int = Field(description="replica slots held by a live worker, over every shard "
                                            "(at most replicas x shards)")
    stream_length: int = Field(description="bundles not yet answered")
    pending: int = Field(description="delivered to a worker, not yet acknowledged (in flight)")
    waiting: int = Field(description="not yet delivered")
    in_flight: int = Field(description="bundles the node's live workers have taken and not finished (their queue fill)")
    requests: int
    requests_per_s: float
    bundles_per_s: float
    cpu_seconds: float = Field(0.0, description="CPU seconds its replicas spent computing in this session")
    pending_cpu_seconds: float = Field(0.0, description="stream_length x the CPU seconds per bundle measured "
                                                        "so far: the work waiting, what the autoscaler follows")


class ClusterSession(BaseModel):
    session: str
    network: str
    job: str | None
    nodes: list[ClusterNode]


class Cluster(BaseModel):
    workers: dict[str, list[str]] = Field(description="live worker ids by kind (lightop, mux, renderer, coordinator)")
    sessions: list[ClusterSession]

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"workers": {"lightop": ["lightop-host-1-ab12"], "renderer": [], "mux": [],
                     "coordinator": ["coordinator-host-1234"]},
         "sessions": [{"session": "pt-1a2b3c4d5e", "network": "pt", "job": JOB_ID,
                       "nodes": [{"name": "pathtrace", "op": "pathtrace", "replicas": 2, "replicas_alive": 2,
                                  "stream_length": 3, "pending": 2, "waiting": 1, "in_flight": 2, "requests": 120000,
                                  "requests_per_s": 520000.0, "bundles_per_s": 64.0}]}]}]})


class Health(BaseModel):
    status: str


class Ready(BaseModel):
    status: Literal["ready", "unavailable", "full"]
    reason: str | None = None
