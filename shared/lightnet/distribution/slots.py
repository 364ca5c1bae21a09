"""Which worker serves which replica: a key per slot, set-if-absent with a TTL, renewed by its holder.

A worker that dies stops renewing; its key expires and the slot is free for a spare, while the
other replicas of the node adopt its stream (see host.py).
"""

from __future__ import annotations

import threading
import time
from contextlib import suppress
from typing import Callable

import redis

from .link import RedisErrors

_RENEW = "if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('pexpire', KEYS[1], ARGV[2]) else return 0 end"
_RELEASE = "if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('del', KEYS[1]) else return 0 end"


def claim(r: redis.Redis, key: str, owner: str, ttl_ms: int, record: str | None = None) -> bool:
    """Take a free slot; with ``record`` (the session's record key), only while the session lives:
    a claim racing with the session's end would bring the deleted slot key back."""
    if record is None:
        return bool(r.set(key, owner, nx=True, px=ttl_ms))
    from ..errors import SessionEnded
    from .guard import live_call
    try:
        return bool(live_call(r, record, "set", key, owner, "NX", "PX", ttl_ms))
    except SessionEnded:
        return False


def renew_all(r: redis.Redis, keys: list[str], owner: str, ttl_ms: int) -> list[bool]:
    """Extend the slots ``owner`` still holds, in one round trip (a worker renews its slots five
    times a second); for each, whether it was still ``owner``'s."""
    if not keys:
        return []
    p = r.pipeline(transaction=False)
    for k in keys:   # EVAL, not a registered script: a pipeline would need SCRIPT EXISTS (docs/security.md ACLs);
        # as a plain command: a Redis Cluster's pipeline has no eval() but routes EVAL by its key
        p.execute_command("EVAL", _RENEW, 1, k, owner, ttl_ms)
    return [bool(v) for v in p.execute()]


def release(r: redis.Redis, key: str, owner: str) -> None:
    with suppress(*RedisErrors):
        r.eval(_RELEASE, 1, key, owner)


class SlotWatch:
    """Cached liveness of a set of slot keys (one MGET every ``period`` seconds, on demand)."""

    def __init__(self, r: redis.Redis, keys: list[str], period: float = 0.5):
        self.r = r
        self.keys = list(keys)
        self.period = period
        self._held = [True] * len(keys)
        self._t = -1e9
        self._lock = threading.Lock()

    def held(self) -> list[bool]:
        now = time.monotonic()
        with self._lock:
            if now - self._t > self.period:
                self._t = now
                try:
                    self._held = [v is not None for v in self.r.mget(self.keys)]
                except RedisErrors:
                    pass  # keep the last view rather than declare everyone dead
            return list(self._held)

    def alive(self, i: int) -> Callable[[], bool]:
        return lambda: self.held()[i]
