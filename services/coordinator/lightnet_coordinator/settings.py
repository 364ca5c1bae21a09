"""How one coordinator service is configured (flags of ``lightnet serve coordinator``, environment)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from lightnet.distribution.options import ClusterOptions
from lightnet.errors import LightnetError
from lightnet.jobs.limits import Limits


def _examples_dir() -> Path | None:
    env = os.environ.get("LIGHTNET_EXAMPLES")
    if env:
        return Path(env)
    import lightnet
    p = Path(lightnet.__file__).resolve().parents[2] / "examples"  # a checkout: shared/lightnet -> repo
    return p if p.is_dir() else None


@dataclass
class AppSettings:
    redis_url: str = "redis://localhost:6379/0"
    data_dir: Path = Path("lightnet-data")
    token: str | None = None
    concurrency: int = 2
    render_threads: int | None = None     # tile threads per job (in-process renderer); None: all cores
    lease_ms: int = 5000
    limits: Limits = field(default_factory=Limits)
    options: ClusterOptions = field(default_factory=ClusterOptions)
    run_jobs: bool = True                 # False: an API-only process (jobs driven elsewhere)
    examples_dir: Path | None = field(default_factory=_examples_dir)
    name: str | None = None

    @classmethod
    def from_env(cls, **over) -> "AppSettings":
        env = os.environ
        kw: dict = {}
        for name, key, kind in (("redis_url", "LIGHTNET_REDIS", str), ("data_dir", "LIGHTNET_DATA_DIR", Path),
                                ("token", "LIGHTNET_API_TOKEN", str), ("concurrency", "LIGHTNET_MAX_RUNNING", int),
                                ("lease_ms", "LIGHTNET_JOB_LEASE_MS", int),
                                ("render_threads", "LIGHTNET_RENDER_THREADS", int)):
            if env.get(key):
                try:
                    kw[name] = kind(env[key])
                except ValueError:  # only int() refuses a value
                    raise LightnetError(f"{key}: expected an integer, got {env[key]!r}") from None
        kw["limits"] = Limits.from_env()
        kw["options"] = ClusterOptions.from_env()
        kw.update({k: v for k, v in over.items() if v is not None})
        s = cls(**kw)
        if s.concurrency < 0:
            raise LightnetError(f"concurrency: must be >= 0 (0: serve the API only), got {s.concurrency}")
        if s.render_threads is not None and s.render_threads < 1:
            raise LightnetError(f"render threads: must be >= 1, got {s.render_threads}")
        if s.concurrency == 0:
            s.run_jobs = False
        if s.lease_ms < 500:
            raise LightnetError(f"LIGHTNET_JOB_LEASE_MS: must be >= 500, got {s.lease_ms}")
        return s
