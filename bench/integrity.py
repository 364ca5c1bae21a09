"""Cost of the hardening on the wire path: signing (LIGHTNET_CLUSTER_KEY) and the host's request checks.

Prints, for one 8192-request bundle (the default bundle size), encode and decode without and with a
cluster key, the raw HMAC-SHA256 (and keyed BLAKE2b for comparison), and RequestBundle.problems.
Best of 5 rounds of 50; run: .venv/bin/python bench/integrity.py
"""

from __future__ import annotations

import hashlib
import hmac
import os
import time

import numpy as np

from lightnet.distribution.codec import Header, decode, encode
from lightnet.distribution.keys import SessionKeys
from lightnet.lighting.bundle import RequestBundle

N = 8192


def best(f, rounds: int = 5, n: int = 50) -> float:
    out = 1e9
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(n):
            f()
        out = min(out, (time.perf_counter() - t) / n)
    return out * 1e3


def main() -> None:
    rng = np.random.default_rng(1)
    unit = lambda a: a / np.linalg.norm(a, axis=1)[:, None]  # noqa: E731
    b = RequestBundle(rng.random((N, 3)), unit(rng.random((N, 3)) + 0.1), unit(rng.random((N, 3)) + 0.1),
                      np.zeros(N, np.int32), np.arange(N, dtype=np.uint64))
    h = Header("request", "net", "node", "b:1", reply_to=SessionKeys("s").reply("x"))
    print(f"load average {os.getloadavg()[0]:.1f}; one bundle of {N} requests")
    rows = []
    for label, key in (("unsigned", None), ("signed", "x" * 32)):
        if key is None:
            os.environ.pop("LIGHTNET_CLUSTER_KEY", None)
        else:
            os.environ["LIGHTNET_CLUSTER_KEY"] = key
        raw = encode(h, b.arrays())
        rows.append((label, len(raw), best(lambda: encode(h, b.arrays())), best(lambda: decode(raw))))
    os.environ.pop("LIGHTNET_CLUSTER_KEY", None)
    print(f"{'':10} {'bytes':>8} {'encode ms':>10} {'decode ms':>10}")
    for label, size, e, d in rows:
        print(f"{label:10} {size:8d} {e:10.3f} {d:10.3f}")
    body, k = os.urandom(rows[0][1]), b"k" * 32
    t = best(lambda: hmac.new(k, body, hashlib.sha256).digest())
    t2 = best(lambda: hashlib.blake2b(body, key=k, digest_size=32).digest())
    print(f"HMAC-SHA256 alone: {t:.3f} ms ({len(body) / t / 1e3:.0f} MB/s); keyed BLAKE2b: {t2:.3f} ms "
          f"({len(body) / t2 / 1e3:.0f} MB/s)")
    print(f"RequestBundle.problems (ranges, finite, unit): {best(lambda: b.problems({'materials': 7})):.3f} ms")


if __name__ == "__main__":
    main()
