"""The LightOp facade: the one interface every lighting operator, proxy and multiplexer implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..sampling.rng import stream_key
from .bundle import RequestBundle


@dataclass(frozen=True)
class Param:
    """One declared parameter of an operator: its type, default and an optional check."""

    type: type | tuple[type, ...]
    default: Any
    doc: str = ""
    check: Any = None  # callable(value) -> error message or None


@dataclass
class NodeContext:
    """What a node knows about its place in the network: its name and the network's seed."""

    name: str
    seed: int = 0
    extra: dict = field(default_factory=dict)


class LightOp(ABC):
    """A lighting operator: ``compute(requests) -> radiance``.

    ``compute`` returns an (n, 3) float64 array: for each request, the radiance this operator's
    light sends from the request's position toward its ``wo``. It must be a pure function of the
    requests (randomness keyed by ``sample_id``), so any bundling or placement gives the same image.
    ``setup`` runs once before the first request (photon shooting, cache pre-passes).
    """

    PARAMS: ClassVar[dict[str, Param]] = {}
    INPUTS: ClassVar[tuple[int, int | None]] = (0, 0)  # (min, max) number of inputs

    def __init__(self, scene, params: dict, inputs: list["LightOp"], ctx: NodeContext):
        self.scene = scene
        self.params = params
        self.inputs = inputs
        self.ctx = ctx
        self.name = ctx.name
        self.key = stream_key(ctx.seed, ctx.name)

    def setup(self) -> None:
        """Prepare before serving requests; default: nothing."""

    @abstractmethod
    def compute(self, requests: RequestBundle) -> np.ndarray:
        """Radiance (n, 3) toward each request's wo."""

    def close(self) -> None:
        """Release resources; default: nothing."""
