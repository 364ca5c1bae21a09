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

    # Setup protocol. An operator whose preparation splits into independent work items (photon
    # chunks) declares them, so a cluster can fan them out over replicas and merge the results:
    #   n = op.setup_tasks(); parts = [op.run_setup_task(i) for i in range(n)]; op.finish_setup(parts)
    # must leave the operator exactly as op.setup() does. Results are dicts of numpy arrays.

    def setup_tasks(self) -> int:
        """Number of independent setup work items (0: nothing to fan out)."""
        return 0

    def run_setup_task(self, index: int) -> dict[str, np.ndarray]:
        """Do work item ``index``; a pure function of the op's params, scene and seed."""
        raise NotImplementedError(f"{type(self).__name__} has no setup tasks")

    def finish_setup(self, results: list[dict[str, np.ndarray]]) -> None:
        """Take the results of every work item, in index order; default: nothing."""

    def setup(self) -> None:
        """Prepare before serving requests: by default runs every setup task here, in order."""
        n = self.setup_tasks()
        if n:
            self.finish_setup([self.run_setup_task(i) for i in range(n)])

    @abstractmethod
    def compute(self, requests: RequestBundle) -> np.ndarray:
        """Radiance (n, 3) toward each request's wo."""

    def close(self) -> None:
        """Release resources; default: nothing."""
