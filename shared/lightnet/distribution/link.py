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
import redis.cluster
from redis.backoff import ExponentialBackoff
from redis.connection import Encoder, PythonRespSerializer
from redis.retry import Retry

from .. import settings
from ..errors import ClusterError

# A Redis Cluster that is failing over a master answers CLUSTERDOWN or leaves a slot uncovered for a
# moment: for a loop that rides out an outage, the same as a lost connection.
# No node reachable at all is that too; these two are no RedisError, hence RedisErrors below for the
# loops that catch every Redis failure.
ConnectionErrors = (redis.ConnectionError, redis.TimeoutError, redis.exceptions.ClusterDownError,
                    redis.exceptions.SlotNotCoveredError, redis.exceptions.RedisClusterUnreachableError)
RedisErrors = (redis.RedisError,) + ConnectionErrors

ENV_PASSWORD = settings.REDIS_PASSWORD.name
ENV_PASSWORD_FILE = settings.REDIS_PASSWORD_FILE.name


# up to the last @ of the authority; a scheme may hold + (redis+cluster://)
_USERINFO_PW = re.compile(r"^([a-z][a-z0-9+.-]*://[^/@:]*):([^/]*)@", re.I)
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


CLUSTER_SCHEMES = ("redis+cluster://", "rediss+cluster://")
SCHEMES = ("redis://", "rediss://", "unix://") + CLUSTER_SCHEMES


def is_cluster_url(url: str) -> bool:
    """Whether ``url`` names a Redis Cluster (``redis+cluster://`` or ``rediss+cluster://``)."""
    return url.startswith(CLUSTER_SCHEMES)


def is_cluster(r) -> bool:
    """Whether the client ``r`` talks to a Redis Cluster (commands then must not cross hash slots)."""
    return isinstance(r, (redis.RedisCluster, redis.cluster.ClusterPipeline))


def connect(url: str, socket_timeout: float = 15.0, retries: int = 4) -> redis.Redis:
    """A client for ``redis://host:port/db`` (or a Redis Cluster, ``redis+cluster://host:port,...``:
    ``cluster_seeds``); thread-safe (a pool), bytes in and out.

    A command that meets a connection error or timeout is retried ``retries`` times with backoff.
    redis-py applies the same retries again to the health-check PING inside each attempt, so one
    command against a Redis that accepts but never answers can take about
    ``(retries + 1) ** 2 * socket_timeout``: a caller with a deadline of its own (a probe) passes 0.
    """
    if not url.startswith(SCHEMES):
        raise ClusterError("cluster URL must start with redis://, rediss://, unix://, redis+cluster:// or "
                           f"rediss+cluster://, got {redact(url)!r}")
    if is_cluster_url(url):
        return _connect_cluster(url, socket_timeout, retries)
    # A password in the URL wins (redis-py lets URL options override keywords).
    return redis.Redis.from_url(
        url, password=password_from_env(), decode_responses=False, socket_timeout=socket_timeout, socket_connect_timeout=3.0,
        socket_read_size=1 << 20,  # bundles are hundreds of kB: fewer, larger reads
        retry=Retry(ExponentialBackoff(cap=0.5, base=0.02), retries),
        retry_on_error=[redis.ConnectionError, redis.TimeoutError], health_check_interval=30,
        command_packer=_PACKER)


def cluster_seeds(url: str) -> tuple[list[tuple[str, int]], dict]:
    """The seed nodes of ``redis+cluster://[user:password@]host:port[,host:port...][/0][?options]`` and
    the connection keywords its user info and options give (username, password, ssl, ssl_*: the
    same query options as a ``redis://`` URL). Raises ClusterError naming what is wrong."""
    scheme, rest = url.split("://", 1)
    rest, _, query = rest.partition("?")
    authority, _, path = rest.partition("/")
    if path.strip("/") not in ("", "0"):
        raise ClusterError(f"{redact(url)}: a Redis Cluster has only database 0, got /{path}")
    userinfo, _, hosts = authority.rpartition("@")
    seeds = []
    for part in hosts.split(","):
        host, sep, port = part.strip().rpartition(":")
        host = host.strip("[]")   # [::1]:7000
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ClusterError(f"{redact(url)}: seed node {part!r} is not host:port")
        seeds.append((host, int(port)))
    # the options (ssl_ca_certs=..., ...) parsed and typed as redis-py parses them for one Redis
    base = "rediss" if scheme.startswith("rediss") else "redis"
    kw = {k: v for k, v in redis.connection.parse_url(f"{base}://{userinfo + '@' if userinfo else ''}"
                                                       f"{seeds[0][0]}:{seeds[0][1]}?{query}").items()
          if k not in ("host", "port", "db", "connection_class")}
    if base == "rediss":
        kw["ssl"] = True
    return seeds, kw


CLUSTER_RETRIES = 40


def _connect_cluster(url: str, socket_timeout: float, retries: int) -> redis.RedisCluster:
    """A RedisCluster client (redis-py's): it learns the slot map from the seeds, sends each command
    to the master of its key's slot, follows MOVED/ASK and relearns the map after a failover."""
    from redis.cluster import ClusterNode
    seeds, kw = cluster_seeds(url)
    kw.setdefault("password", password_from_env())
    ssl = kw.pop("ssl", False)
    return redis.RedisCluster(
        startup_nodes=[ClusterNode(h, p) for h, p in seeds], decode_responses=False,
        socket_timeout=socket_timeout, socket_connect_timeout=3.0, socket_read_size=1 << 20,
        # A master's failover takes seconds (cluster-node-timeout, then the election): commands ride it
        # out here, each retried up to about 20 s, rather than fail the frame.
        retry=Retry(ExponentialBackoff(cap=0.5, base=0.02), retries and max(retries, CLUSTER_RETRIES)),
        health_check_interval=30, ssl=ssl,
        connection_class=_PackedSSLConnection if ssl else _PackedConnection, **kw)


def cluster_epoch(r) -> int | None:
    """A Redis Cluster's current epoch, which every failover raises (so a caller can tell that writes
    Redis acknowledged may be lost: replication is asynchronous), or None (no cluster, no answer)."""
    if not is_cluster(r):
        return None
    try:
        info = r.cluster_info(target_nodes=redis.RedisCluster.RANDOM)
    except RedisErrors + (OSError,):
        return None
    try:
        return int(info["cluster_current_epoch"])
    except (KeyError, TypeError, ValueError):
        return None


def async_connect(url: str):
    """A ``redis.asyncio`` client for the same URL and password as ``connect`` (the HTTP app's event
    streams read Redis without a thread each); a Redis Cluster URL gives an async RedisCluster."""
    import redis.asyncio as aioredis
    if not url.startswith(SCHEMES):
        raise ClusterError(f"cluster URL must start with one of {', '.join(SCHEMES)}, got {redact(url)!r}")
    if is_cluster_url(url):
        from redis.asyncio.cluster import ClusterNode
        seeds, kw = cluster_seeds(url)
        kw.setdefault("password", password_from_env())
        return aioredis.RedisCluster(startup_nodes=[ClusterNode(h, p) for h, p in seeds],
                                     socket_connect_timeout=3.0, **kw)
    return aioredis.from_url(url, password=password_from_env(), socket_connect_timeout=3.0)


# Replies are parsed by hiredis (a dependency) when installed, but commands are packed by redis-py's
# Python packer: it hands large arguments (bundles) to the socket as they are, where hiredis's packer
# copies every bundle into one new buffer first (measured: 1.2 against 0.3 ms for a 720 kB XADD).
# Stateless, so one instance serves every connection.
_PACKER = PythonRespSerializer(6000, Encoder("utf-8", "strict", False).encode)


class _PackedConnection(redis.Connection):
    """A cluster node's connection with the packer above (RedisCluster takes a connection class,
    not a packer)."""

    def __init__(self, **kw):
        super().__init__(command_packer=_PACKER, **kw)


class _PackedSSLConnection(redis.SSLConnection):
    def __init__(self, **kw):
        super().__init__(command_packer=_PACKER, **kw)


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
