"""Render jobs: the store in Redis (records, queue, leases), the runner that drives them, their images,
scene intake and the limits of one job or upload; ``submit`` queues a job from a request in one call."""

from .submit import RequestError, submit

__all__ = ["RequestError", "submit"]
