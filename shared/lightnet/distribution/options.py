"""Tunables of a distributed session, published with the network so every process agrees."""

from __future__ import annotations

from dataclasses import dataclass, fields

from .. import settings
from ..errors import ClusterError
from .proxy import STRATEGIES


@dataclass
class ClusterOptions:
    """How bundles are packed, routed and recovered; one value per session."""

    window: int = 3                  # bundles in flight per target (the paper's W)
    max_requests: int = 16384        # requests per bundle (fixed costs per bundle: round trips, thread hand-offs;
                                     # measured in docs/performance.md; ops compute as fast at 8k as at 64k)
    max_wait: float = 0.002          # seconds a bundle waits to fill
    preferred: int = 16384           # a replica's preferred bundle size (the mux splits larger ones)
    strategy: str = "least-depth"    # least-depth | round-robin | shared
    mux: str = "embedded"            # embedded (in each caller) | service (lightnet serve mux)
    idle_ms: int = 5000              # a pending bundle idle this long belongs to a dead worker
    max_deliveries: int = 3          # then it goes to the dead-letter stream
    slot_ttl_ms: int = 3000          # a worker holding a replica renews its claim within this
    reply_timeout: float = 600.0     # a caller gives up on a bundle after this
    ready_timeout: float = 120.0     # the coordinator waits this long for workers to set up
    no_worker_timeout: float = 10.0  # ...but gives up after this if no lightop worker is connected at all
    max_bytes: int = 64 << 20        # largest message a decoder accepts
    setup_max_bytes: int = 512 << 20 # largest setup-task result (photon chunks)

    @classmethod
    def from_dict(cls, d: dict) -> "ClusterOptions":
        if not isinstance(d, dict):
            raise ClusterError("options: expected a mapping of option names to values")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ClusterError(f"options: unknown option(s) {', '.join(map(str, unknown))} "
                               f"(known: {', '.join(sorted(known))})")
        opts = cls(**d)
        opts.check()
        return opts

    @classmethod
    def from_env(cls) -> "ClusterOptions":
        """The options in ``LIGHTNET_CLUSTER_OPTIONS`` (JSON), the defaults where it is not set."""
        return cls.from_dict(settings.CLUSTER_OPTIONS.get())   # ClusterError naming the variable if not JSON

    def check(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ClusterError(f"strategy: must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}")
        if self.mux not in ("embedded", "service"):
            raise ClusterError(f"mux: must be embedded or service, got {self.mux!r}")
        for k in ("window", "max_requests", "preferred", "idle_ms", "max_deliveries", "slot_ttl_ms"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ClusterError(f"{k}: must be a positive integer, got {v!r}")
        for k in ("max_wait", "reply_timeout", "ready_timeout", "no_worker_timeout"):
            v = getattr(self, k)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v >= 0:
                raise ClusterError(f"{k}: must be a non-negative number, got {v!r}")
        for k in ("max_bytes", "setup_max_bytes"):
            v = getattr(self, k)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1024:
                raise ClusterError(f"{k}: must be an integer >= 1024, got {v!r}")
