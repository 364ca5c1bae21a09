"""Test-only LightOps that workers import with ``--import helpers.plugin_ops`` (``PYTHONPATH=<repo>/tests``,
as helpers.cluster.plugin_workers starts them)."""

from __future__ import annotations

import time

import numpy as np
import redis

from lightnet.lighting.direct import Direct
from lightnet.lighting.facade import LightOp, Param
from lightnet.lighting.pathtrace import PathTrace
from lightnet.lighting.registry import register


@register("test_chunks")
class Chunks(LightOp):
    """A setup protocol with ``tasks`` work items; radiance = the merged sum, so a wrong merge shows."""

    PARAMS = {"tasks": Param(int, 6, "setup work items")}

    def setup_tasks(self) -> int:
        return self.params["tasks"]

    def run_setup_task(self, index: int) -> dict[str, np.ndarray]:
        return {"v": np.array([index + 1.0, 2.0 ** index, 1.0])}

    def finish_setup(self, results):
        self.total = np.sum([r["v"] for r in results], axis=0) / 100.0
        self.order = [float(r["v"][0]) for r in results]

    def compute(self, requests):
        assert self.order == sorted(self.order)
        return np.tile(self.total, (len(requests), 1)) * (1 + requests.material[:, None] * 0)


POISON = np.uint64(1 << 40)   # requests with sample ids from here on make test_poisonable raise


@register("test_poisonable")
class Poisonable(LightOp):
    """Radiance = f(sample_id), except that a bundle holding a sample id >= POISON raises: input that
    passes every check and still fails the op on every attempt."""

    def compute(self, requests):
        if (requests.sample_id >= POISON).any():
            raise RuntimeError("poisoned request")
        s = (requests.sample_id % np.uint64(1000)).astype(float) / 1000.0
        return np.stack([s, 1 - s, 0.5 + 0 * s], axis=1)


GATE_PARAMS = {"gate": Param(str, "", "'redis-url key': hold while that key exists ('': never hold)"),
               "hold_from": Param(int, 0, "the first sample id (pixel * spp + sample) held")}


def wait_at_gate(params: dict, requests) -> None:
    """Hold while the gate key exists if the bundle has a sample id >= ``hold_from``."""
    if params["gate"] and (requests.sample_id >= np.uint64(params["hold_from"])).any():
        url, key = params["gate"].split(" ", 1)
        r = redis.Redis.from_url(url, socket_timeout=5)
        deadline = time.monotonic() + 120   # a forgotten gate fails the test, it does not hang it
        while r.exists(key) and time.monotonic() < deadline:
            time.sleep(0.02)


@register("test_gated_pathtrace")
class GatedPathTrace(PathTrace):
    """The path tracer, except that a bundle holding a sample id >= ``hold_from`` waits while the
    Redis key named by ``gate`` exists: a test can stop a frame part-way, at a point it chooses, and
    the image is still the path tracer's (same node, same streams)."""

    PARAMS = {**PathTrace.PARAMS, **GATE_PARAMS}

    def compute(self, requests):
        wait_at_gate(self.params, requests)
        return super().compute(requests)


@register("test_gated_direct")
class GatedDirect(Direct):
    """``direct``, gated as ``test_gated_pathtrace`` is."""

    PARAMS = {**Direct.PARAMS, **GATE_PARAMS}

    def compute(self, requests):
        wait_at_gate(self.params, requests)
        return super().compute(requests)
