"""Container health checks: is this container's worker announced in Redis, is the API ready?

``lightnet serve lightop|mux|renderer`` renews ``ln:worker:{kind}:{kind}-{hostname}-...`` every
poll (it expires after 3 s), so the key is there exactly while the worker's loop runs and reaches
Redis. Exit 0 if it is, 1 if not.

``--redis-down-ok`` (liveness probes) also passes when Redis itself is unreachable or does not
answer (one try, 3 s socket timeout, inside the probes' 5 s): workers ride out a Redis outage by
design, and restarting them all would not bring Redis back.
``coordinator``: ``GET /readyz`` on this container's API answers 200 (the API is up and reaches
Redis); the port is ``LIGHTNET_PORT`` (default 8000).
Usage: python healthcheck.py lightop|mux|renderer|coordinator [--redis-down-ok]
"""

from __future__ import annotations

import socket
import sys
import urllib.error
import urllib.request

import redis

from lightnet import settings
from lightnet.distribution.keys import worker_alive
from lightnet.distribution.link import ConnectionErrors, connect
from lightnet.errors import ClusterError


def coordinator_ready() -> int:
    url = f"http://127.0.0.1:{settings.PORT.get()}/readyz"
    try:
        with urllib.request.urlopen(url, timeout=4) as resp:
            print(f"{url}: {resp.status}")
            return 0 if resp.status == 200 else 1
    except (urllib.error.URLError, OSError) as exc:
        print(f"{url}: {exc}")
        return 1


def main(argv: list[str]) -> int:
    if argv and argv[0] == "coordinator":
        return coordinator_ready()
    if not argv or argv[0] not in ("lightop", "mux", "renderer"):
        print("usage: healthcheck.py lightop|mux|renderer|coordinator [--redis-down-ok]", file=sys.stderr)
        return 2
    kind, down_ok = argv[0], "--redis-down-ok" in argv[1:]
    url = settings.REDIS.get()
    pattern = worker_alive(kind, f"{kind}-{socket.gethostname()}-*")
    try:  # the services' own connect: password from the URL, LIGHTNET_REDIS_PASSWORD(_FILE); TLS
        # no retries: a Redis that accepts but never answers must fail within the probe's 5 s
        # timeout (a killed probe counts as a failure, even for --redis-down-ok)
        r = connect(url, socket_timeout=3, retries=0)
        found = next(iter(r.scan_iter(match=pattern, count=1000)), None)
    except (redis.AuthenticationError, redis.ResponseError, ClusterError) as exc:
        # a wrong or missing password is no outage to ride out (AuthenticationError is a
        # ConnectionError to redis-py): the worker cannot work either
        print(f"redis refused: {exc}")
        return 1
    except ConnectionErrors as exc:   # also a Redis Cluster with no node reachable
        print(f"redis unreachable: {exc}")
        return 0 if down_ok else 1
    except (redis.RedisError, redis.exceptions.RedisClusterException) as exc:
        print(f"redis error: {exc}")
        return 1
    if found is None:
        print(f"no live {kind} worker of host {socket.gethostname()} in Redis")
        return 1
    print(f"ok: {found.decode()}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
