"""How one coordinator service is configured (flags of ``lightnet serve coordinator``, environment)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lightnet import settings as env_settings
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import LightnetError
from lightnet.jobs.limits import Limits


def _examples_dir() -> Path | None:
    env = env_settings.EXAMPLES.get()
    if env is not None:
        return env
    import lightnet
    p = Path(lightnet.__file__).resolve().parents[2] / "examples"  # a checkout: shared/lightnet -> repo
    return p if p.is_dir() else None


@dataclass
class AppSettings:
    # the defaults are the variables' (lightnet/settings.py), so one place states them
    redis_url: str = env_settings.REDIS.default
    data_dir: Path = env_settings.DATA_DIR.default
    token: str | None = None
    concurrency: int = env_settings.MAX_RUNNING.default
    render_threads: int | None = None     # tile threads per job (in-process renderer); None: all cores
    lease_ms: int = env_settings.JOB_LEASE_MS.default
    limits: Limits = field(default_factory=Limits)
    options: ClusterOptions = field(default_factory=ClusterOptions)
    run_jobs: bool = True                 # False: an API-only process (jobs driven elsewhere)
    examples_dir: Path | None = field(default_factory=_examples_dir)
    name: str | None = None
    body_timeout_s: float = env_settings.BODY_TIMEOUT_S.default  # nothing of a body arrives this long: 408

    @classmethod
    def from_env(cls, **over) -> "AppSettings":
        # each from its variable (lightnet/settings.py: names, defaults, a LightnetError naming a bad one)
        kw: dict = {name: s.get() for name, s in (
            ("redis_url", env_settings.REDIS), ("data_dir", env_settings.DATA_DIR), ("token", env_settings.API_TOKEN),
            ("concurrency", env_settings.MAX_RUNNING), ("lease_ms", env_settings.JOB_LEASE_MS),
            ("render_threads", env_settings.RENDER_THREADS), ("body_timeout_s", env_settings.BODY_TIMEOUT_S))}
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
        if s.body_timeout_s < 1:
            raise LightnetError(f"LIGHTNET_BODY_TIMEOUT_S: must be >= 1, got {s.body_timeout_s}")
        if s.lease_ms < 500:
            raise LightnetError(f"LIGHTNET_JOB_LEASE_MS: must be >= 500, got {s.lease_ms}")
        return s


def redis_url_warnings(url: str) -> list[str]:
    """What the Redis URL turns off that a deployment should know about: TLS without certificate
    (or host name) verification is open to a man in the middle, and redis-py says nothing."""
    from urllib.parse import parse_qs, urlsplit
    try:
        q = {k.lower(): v[-1].strip().lower() for k, v in parse_qs(urlsplit(url).query).items()}
    except ValueError:
        return []
    out = []
    if q.get("ssl_cert_reqs") in ("none", "optional", "cert_none", "cert_optional"):
        out.append(f"the Redis URL sets ssl_cert_reqs={q['ssl_cert_reqs']}: the TLS certificate of Redis is not "
                   "verified (anyone on the path can pose as it); remove it and set ssl_ca_certs instead")
    if q.get("ssl_check_hostname") in ("false", "0", "no"):
        out.append("the Redis URL sets ssl_check_hostname=false: the TLS certificate's host name is not checked")
    return out
