"""The cluster: live workers and, per session, each cluster node's queues and rates."""

from __future__ import annotations

from fastapi import APIRouter

from .. import models
from ..deps import Sampler
from .common import COMMON

router = APIRouter(tags=["cluster"])


@router.get("/cluster", response_model=models.Cluster, responses=COMMON,
            summary="Live workers, and per session each cluster node's queues and rates")
def cluster(sampler: Sampler):
    return sampler.snapshot()
