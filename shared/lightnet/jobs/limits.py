"""Limits of the job service: what one job or upload may ask for, configurable per deployment.

Going past a limit is a ``LimitError`` naming the limit and the field, so an HTTP layer can answer
413 (sizes) or 422 (values) with a message the user can act on.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from .. import limits as document_limits
from .. import settings
from ..errors import LightnetError, LimitError  # noqa: F401 - LimitError lives in errors.py; importable here as before


@dataclass
class Limits:
    """Per-deployment caps (override with LIGHTNET_LIMITS='{"max_spp": 256}')."""

    max_width: int = 4096
    max_height: int = 4096
    max_pixels: int = 4096 * 4096
    max_spp: int = 4096
    # the scene document itself; the document reader's cap (LIGHTNET_MAX_DOCUMENT_BYTES) by default
    # and at most (__post_init__): one limit, named max_scene_bytes in the API's answers
    max_scene_bytes: int = field(default_factory=lambda: document_limits.limit(document_limits.DOCUMENT_BYTES))
    max_upload_bytes: int = 256 << 20    # a whole upload: scene plus meshes
    max_meshes: int = 64
    max_queued_jobs: int = 1000
    # a job's estimated work, width x height x spp (pixel-samples): the other caps allow 4096^3
    max_pixel_samples: int = 4096 * 4096 * 4096

    def __post_init__(self) -> None:
        # a scene document over the document reader's cap could not be read whatever this says
        self.max_scene_bytes = min(self.max_scene_bytes, document_limits.limit(document_limits.DOCUMENT_BYTES))

    @classmethod
    def from_env(cls, env: dict | None = None) -> "Limits":
        """The limits in ``LIGHTNET_LIMITS`` (of ``env`` if given), the defaults where it is not set."""
        doc = settings.LIMITS.get(env)   # LightnetError naming the variable if not JSON
        if not isinstance(doc, dict):
            raise LightnetError("LIGHTNET_LIMITS: expected a JSON object of limit names to integers")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise LightnetError(f"LIGHTNET_LIMITS: unknown limit(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        for k, v in doc.items():
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise LightnetError(f"LIGHTNET_LIMITS: {k} must be a positive integer, got {v!r}")
        return cls(**doc)

    def check_value(self, limit: str, field: str, value: int) -> None:
        cap = getattr(self, limit)
        if value > cap:
            raise LimitError(limit, field, f"{field}: {value} exceeds the limit {limit} = {cap}")

    def check_size(self, limit: str, field: str, size: int) -> None:
        cap = getattr(self, limit)
        if size > cap:
            raise LimitError(limit, field, f"{field}: {size} bytes exceeds the limit {limit} = {cap} bytes",
                             too_large=True)

    def check_resolution(self, width: int, height: int) -> None:
        self.check_value("max_width", "width", width)
        self.check_value("max_height", "height", height)
        self.check_value("max_pixels", "width*height", width * height)

    def check_spec(self, spec, width: int | None = None, height: int | None = None) -> None:
        """Every limit a queued job's spec (``store.JobSpec``) is under, checked again wherever a
        spec is read back (a record in Redis may have been written by anyone who can write there).
        ``width``/``height``: the resolution it renders at (the scene's, when the spec says 0)."""
        for f in ("spp", "width", "height", "tile_size", "seed", "priority"):
            v = getattr(spec, f)
            if not isinstance(v, int) or isinstance(v, bool) or (f in ("spp", "tile_size") and v < 1):
                raise LightnetError(f"{f}: expected a positive integer, got {str(v)[:40]!r}")
        w, h = width or spec.width, height or spec.height
        self.check_value("max_spp", "spp", spec.spp)
        if w and h:
            self.check_resolution(w, h)
            self.check_value("max_pixel_samples", "width*height*spp", w * h * spec.spp)
