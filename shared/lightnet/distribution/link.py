"""Redis connections for lightnet: binary-safe, bounded socket timeouts, retries with backoff.

redis-py retries a command a few times on a lost connection; loops that must outlive a longer
outage (a worker waiting for Redis to come back) wrap their body in ``Backoff``.
"""

from __future__ import annotations

import random
import re
import threading
import time

from urllib.parse import unquote

import redis
from redis.backoff import ExponentialBackoff
from redis.connection import Encoder, PythonRespSerializer
from redis.retry import Retry

from .. import settings
from ..errors import ClusterError

ConnectionErrors = (redis.ConnectionError, redis.TimeoutError)

ENV_PASSWORD = settings.REDIS_PASSWORD.name
ENV_PASSWORD_FILE = settings.REDIS_PASSWORD_FILE.name


_USERINFO_PW = re.compile(r"^([a-z]+://[^/@:]*):([^/]*)@", re.I)  # up to the last @ of the authority
_QUERY_PW = re.compile(r"([?&]password=)([^&#]*)", re.I)


def redact(url: str) -> str:
    """``url`` fit for logs, errors and process titles: any password replaced by ``***``."""
    return _QUERY_PW.sub(r"\1***", _USERINFO_PW.sub(r"\1:***@", url))


def without_password(url: str) -> tuple[str, str | None]:
    """``url`` with its password (user info or ``?password=``) removed, and the password."""
    pw = None
    m = _USERINFO_PW.match(url)
    if m:
        pw = unquote(m.group(2))
        url = m.group(1) + "@" + url[m.end():]
        url = url.replace("://@", "://", 1)
    m = _QUERY_PW.search(url)
    if m:
        pw = unquote(m.group(2))
        sep, rest = m.group(1)[0], url[m.end():]
        if rest.startswith("&"):  # keep the separator for the parameters that follow
            url = url[:m.start()] + sep + rest[1:]
        else:
            url = url[:m.start()] + rest
    return url, pw


def password_from_env() -> str | None:
    """The Redis password from ``LIGHTNET_REDIS_PASSWORD``, or the file ``LIGHTNET_REDIS_PASSWORD_FILE``
    names (first line), so it need not appear on a command line."""
    pw = settings.REDIS_PASSWORD.get()
    if pw:
        return pw
    path = settings.REDIS_PASSWORD_FILE.get()
    if path is not None:
        try:
            with open(path, encoding="utf-8") as f:
                return f.readline().rstrip("\r\n") or None
        except (OSError, UnicodeDecodeError) as exc:
            raise ClusterError(f"{ENV_PASSWORD_FILE}: cannot read {path}: {exc}") from None
    return None


def connect(url: str, socket_timeout: float = 15.0, retries: int = 4) -> redis.Redis:
    """A client for ``redis://host:port/db``; thread-safe (a pool), bytes in and out.

    A command that meets a connection error or timeout is retried ``retries`` times with backoff.
    redis-py applies the same retries again to the health-check PING inside each attempt, so one
    command against a Redis that accepts but never answers can take about
    ``(retries + 1) ** 2 * socket_timeout``: a caller with a deadline of its own (a probe) passes 0.
    """
    if not url.startswith(("redis://", "rediss://", "unix://")):
        raise ClusterError(f"cluster URL must start with redis://, rediss:// or unix://, got {redact(url)!r}")
    # A password in the URL wins (redis-py lets URL options override keywords).
    return redis.Redis.from_url(
        url, password=password_from_env(), decode_responses=False, socket_timeout=socket_timeout, socket_connect_timeout=3.0,
        socket_read_size=1 << 20,  # bundles are hundreds of kB: fewer, larger reads
        retry=Retry(ExponentialBackoff(cap=0.5, base=0.02), retries),
        retry_on_error=[redis.ConnectionError, redis.TimeoutError], health_check_interval=30,
        command_packer=_PACKER)


# Replies are parsed by hiredis (a dependency) when installed, but commands are packed by redis-py's
# Python packer: it hands large arguments (bundles) to the socket as they are, where hiredis's packer
# copies every bundle into one new buffer first (measured: 1.2 against 0.3 ms for a 720 kB XADD).
# Stateless, so one instance serves every connection.
_PACKER = PythonRespSerializer(6000, Encoder("utf-8", "strict", False).encode)


class Backoff:
    """Exponential backoff with jitter for loops that ride out a Redis outage."""

    def __init__(self, base: float = 0.05, cap: float = 2.0):
        self.base, self.cap, self.n = base, cap, 0

    def reset(self) -> None:
        self.n = 0

    def sleep(self, stop: threading.Event | None = None) -> None:
        d = min(self.cap, self.base * (2 ** self.n)) * (0.5 + random.random() / 2)
        self.n = min(self.n + 1, 20)
        if stop is not None:
            stop.wait(d)
        else:
            time.sleep(d)


def ensure_group(r: redis.Redis, stream: str, group: str) -> None:
    """Create the consumer group (and the stream) if missing."""
    try:
        r.xgroup_create(stream, group, id="0", mkstream=True)
    except redis.ResponseError as exc:
        if "BUSYGROUP" not in str(exc):
            raise


def xautoclaim(r: redis.Redis, stream: str, group: str, consumer: str, min_idle_ms: int,
               start: str = "0-0", count: int = 16) -> tuple[str, list, list]:
    """XAUTOCLAIM as (next cursor, claimed entries, deleted ids).

    Redis 7 answers three elements (the third lists pending ids whose entries were deleted);
    Redis 6.2 answered two. Both are normalised here.
    """
    resp = r.xautoclaim(stream, group, consumer, min_idle_ms, start_id=start, count=count)
    cursor = resp[0].decode() if isinstance(resp[0], bytes) else str(resp[0])
    claimed = [e for e in resp[1] if e and e[1] is not None] if len(resp) > 1 else []
    deleted = list(resp[2]) if len(resp) > 2 else []
    return cursor, claimed, deleted
