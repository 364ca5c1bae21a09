"""What the routes share, reached through FastAPI ``Depends``: each function reads one thing that
``create_app`` put on ``app.state`` (``AppState``), so a route names what it uses in its signature."""

from __future__ import annotations

import hmac
import logging
from typing import Annotated

import redis
import redis.asyncio as aioredis
from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from lightnet.cluster.stats import ClusterSampler
from lightnet.distribution.keys import scene as scene_key
from lightnet.distribution.link import async_connect, connect
from lightnet.errors import LightnetError
from lightnet.jobs import intake
from lightnet.jobs.intake import SceneCache
from lightnet.jobs.runner import JobRunner
from lightnet.jobs.store import JobStore
from lightnet.scene.dependencies import scene_files

from .errors import ApiError
from .image_cache import ImageBuilds
from .metrics import Metrics
from .settings import AppSettings

log = logging.getLogger("lightnet.coordinator.api")


class Examples:
    """The shipped example scenes, stored (again, if Redis lost them) and listed."""

    def __init__(self, r: redis.Redis, settings: AppSettings):
        self.r, self.settings = r, settings
        self._listed: list[dict] | None = None

    def list(self) -> list[dict]:
        listed = self._listed
        if listed is not None and not all(self.r.exists(scene_key(e["scene"])) for e in listed):
            listed = None
        if listed is None:
            listed = []
            d = self.settings.examples_dir
            for p in sorted(d.glob("*/scene.yaml")) if d and d.is_dir() else []:
                try:
                    info = intake.intake(self.r, scene_files(p), p.name, self.settings.limits)
                except LightnetError as exc:
                    log.warning("example %s: %s", p, exc)
                    continue
                listed.append({"name": p.parent.name, "scene": info["id"], **info["camera"]})
            self._listed = listed
        return listed


# The API's Redis client gives up on a Redis that accepts but does not answer (hung, SIGSTOP) after
# this long, once (no retries): a request is answered 503 within about 3 s instead of hanging with
# it. The job runner keeps a patient client of its own (connect()'s defaults).
API_REDIS_TIMEOUT_S = 2.5


class AppState:
    """Everything the routes share: Redis clients, the job store, the scene cache, the runner, metrics."""

    def __init__(self, settings: AppSettings):
        self.settings = settings
        self.redis = connect(settings.redis_url, socket_timeout=API_REDIS_TIMEOUT_S, retries=0)
        # the event streams read Redis without a thread each; the same URL and password as connect()
        self.aredis = async_connect(settings.redis_url)   # a Redis Cluster URL gives an async RedisCluster
        self.store = JobStore(self.redis)
        self.scenes = SceneCache(self.redis, settings.data_dir / "scenes")
        self.sampler = ClusterSampler(self.redis)
        # a sampler of its own: the metrics' background sampling (metrics.py) must not hold the lock
        # that a /v1/cluster request waits on while Redis hangs (that answers 503 within about 3 s)
        self.metrics = Metrics(ClusterSampler(self.redis), self.store)
        self.store.observer = self.metrics.observe   # jobs queued and cancelled through the API
        self.examples = Examples(self.redis, settings)
        self.images = ImageBuilds()   # partial and PNG images: one build per job at a time, cached
        self.runner: JobRunner | None = None  # started by the app's lifespan (unless run_jobs is off)


def app_state(request: Request) -> AppState:
    """The app's ``AppState`` (``create_app`` puts it on ``app.state``)."""
    return request.app.state.lightnet


# async: a dependency that only reads an attribute needs no thread of the pool
async def get_settings(request: Request) -> AppSettings:
    return app_state(request).settings


async def get_redis(request: Request) -> redis.Redis:
    return app_state(request).redis


async def get_aredis(request: Request) -> aioredis.Redis:
    return app_state(request).aredis


async def get_store(request: Request) -> JobStore:
    return app_state(request).store


async def get_scenes(request: Request) -> SceneCache:
    return app_state(request).scenes


async def get_runner(request: Request) -> JobRunner | None:
    return app_state(request).runner


async def get_sampler(request: Request) -> ClusterSampler:
    return app_state(request).sampler


async def get_metrics(request: Request) -> Metrics:
    return app_state(request).metrics


async def get_examples(request: Request) -> Examples:
    return app_state(request).examples


async def get_images(request: Request) -> ImageBuilds:
    return app_state(request).images


Settings = Annotated[AppSettings, Depends(get_settings)]
Redis = Annotated[redis.Redis, Depends(get_redis)]
AsyncRedis = Annotated[aioredis.Redis, Depends(get_aredis)]
Store = Annotated[JobStore, Depends(get_store)]
Scenes = Annotated[SceneCache, Depends(get_scenes)]
Runner = Annotated[JobRunner | None, Depends(get_runner)]
Sampler = Annotated[ClusterSampler, Depends(get_sampler)]
AppMetrics = Annotated[Metrics, Depends(get_metrics)]
ExampleScenes = Annotated[Examples, Depends(get_examples)]
Images = Annotated[ImageBuilds, Depends(get_images)]

_bearer = HTTPBearer(auto_error=False)


async def auth(settings: Settings,
         creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None) -> None:
    """The bearer token every /v1 route asks for when the app has one (``LIGHTNET_API_TOKEN``)."""
    given = creds.credentials.encode() if creds is not None else b""
    if not hmac.compare_digest(given, (settings.token or "").encode()):
        raise ApiError(401, "unauthorized", "missing or wrong bearer token (Authorization: Bearer <token>)",
                       headers={"WWW-Authenticate": "Bearer"})
