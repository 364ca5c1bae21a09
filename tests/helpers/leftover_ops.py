"""Test-only LightOps for test_session_leftovers.py (workers import them with
``--import helpers.leftover_ops``)."""

from __future__ import annotations

import os
import time

import redis

from lightnet.lighting.facade import LightOp
from lightnet.lighting.photons.photonmap import PhotonMapOp
from lightnet.lighting.registry import register

GATE_ENV = "LIGHTNET_TEST_PHOTON_GATE"   # "redis-url key": chunk 0 waits while that key exists


@register("test_gated_photons")
class GatedPhotons(PhotonMapOp):
    """The photon map, except that whoever shoots chunk 0 holds it while the gate key exists: a test
    can kill that worker in the middle of the fan-out, deterministically."""

    def run_setup_task(self, index: int):
        gate = os.environ.get(GATE_ENV)
        if index == 0 and gate:
            url, key = gate.split(" ", 1)
            r = redis.Redis.from_url(url, socket_timeout=5)
            deadline = time.monotonic() + 120   # a forgotten gate fails the test, it does not hang it
            while r.exists(key) and time.monotonic() < deadline:
                time.sleep(0.02)
        return super().run_setup_task(index)


@register("test_failing_setup")
class FailingSetup(LightOp):
    """An op whose setup always fails."""

    def setup(self) -> None:
        raise RuntimeError("this op cannot be set up")

    def compute(self, requests):
        raise AssertionError("never computed")
