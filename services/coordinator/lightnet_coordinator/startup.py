"""What a coordinator says once at start about its Redis: a TLS URL that turns verification off,
and a Redis without persistence (a restart loses every job, queued or running)."""

from __future__ import annotations

import logging
import sys

import redis

from lightnet import logs

from .settings import redis_url_warnings

log = logging.getLogger("lightnet.coordinator")

NO_PERSISTENCE = ("Redis has no persistence (appendonly no, no RDB snapshots): jobs will not survive a Redis "
                  "restart (queued and running jobs vanish); turn AOF on (redis-server --appendonly yes; the "
                  "compose file and the Helm chart do by default)")


def persistence_warning(r: redis.Redis) -> str | None:
    """``NO_PERSISTENCE`` when the Redis keeps nothing on disk, None when it does or cannot say
    (CONFIG refused by an ACL or a managed Redis: then nothing is claimed)."""
    try:
        aof = r.config_get("appendonly")
        save = r.config_get("save")
    except redis.ResponseError:   # CONFIG not granted (the ACL of docs/security.md): INFO tells of AOF
        try:
            info = r.info("persistence")
        except (redis.RedisError, OSError):
            return None
        if isinstance(info, dict) and str(info.get("aof_enabled", "1")) == "0":
            return NO_PERSISTENCE.replace("(appendonly no, no RDB snapshots)", "(appendonly no; RDB unknown)")
        return None
    except (redis.RedisError, OSError):
        return None
    if not isinstance(aof, dict) or not isinstance(save, dict):
        return None  # a Redis Cluster client's per-node answer
    text = {str(k if isinstance(k, str) else k.decode()): str(v if isinstance(v, str) else v.decode())
            for d in (aof, save) for k, v in d.items()}
    if text.get("appendonly") == "yes" or text.get("save", "").strip():
        return None
    return NO_PERSISTENCE


def startup_warnings(r: redis.Redis, url: str) -> list[str]:
    """Every warning for this coordinator's Redis; each also logged and written to stderr."""
    out = redis_url_warnings(url)
    p = persistence_warning(r)
    if p:
        out.append(p)
    for w in out:
        if logs.log_format() == "json":
            # one JSON line at any log level; the print below would be a second, unparsable one
            logs.announce(w, logging.WARNING, log.name)
            continue
        log.warning("%s", w)
        print(f"lightnet serve coordinator: warning: {w}", file=sys.stderr, flush=True)
    return out
