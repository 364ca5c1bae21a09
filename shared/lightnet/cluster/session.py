"""A session: one network published to Redis for one frame, with its scene, settings and options.

The record is JSON (never pickle), size-limited, and re-validated by every worker that reads it:
the manifest goes through the same parser as a file on disk.
"""

from __future__ import annotations

import json
import secrets
import time
from dataclasses import asdict, dataclass

import redis

from ..distribution.keys import GROUP, SESSIONS, SessionKeys
from ..distribution.integrity import sign, verify
from ..distribution.link import ensure_group
from ..distribution.options import ClusterOptions
from ..distribution.placement import cluster_nodes, streamed_nodes, work_streams
from ..distribution.worker import DEAD_LETTERS_KEPT_S
from ..errors import ClusterError, IntegrityError, LightnetError
from ..network.manifest import Manifest, parse_manifest
from ..render import RenderSettings

MAX_RECORD = 4 << 20
MAX_REPORT = 64 << 10


@dataclass
class SessionRecord:
    """What every worker of a session needs to know."""

    session: str
    network: str
    manifest: dict
    scene: str
    settings: dict
    options: dict
    created: float

    def keys(self) -> SessionKeys:
        return SessionKeys(self.session)

    def parsed_manifest(self) -> Manifest:
        return parse_manifest(self.manifest, source=f"session {self.session}")

    def render_settings(self) -> RenderSettings:
        return RenderSettings(**self.settings)

    def cluster_options(self) -> ClusterOptions:
        return ClusterOptions.from_dict(self.options)


def new_session_id(network: str) -> str:
    return f"{network}-{secrets.token_hex(5)}"


def cluster_slots(manifest: Manifest, options: ClusterOptions) -> dict[str, list[tuple[str, int | str]]]:
    """For each cluster node (and "node (mux service)"), its slots as (node, replica or "mux"):
    every slot reports ready before tiles go out, and a live worker must hold one of a node's
    slots for its requests to be served. A collocation group is one entry, "group NAME (its
    nodes)", with every member's slots: one worker per replica serves them all, so it is watched
    (and reported unserved) once."""
    out = {}
    groups = manifest.groups()
    for g, members in groups.items():
        out[group_label(g, members)] = [(m, i) for i in range(manifest.nodes[members[0]].replicas) for m in members]
    for spec in cluster_nodes(manifest):
        if spec.group is None:
            out[spec.name] = [(spec.name, i) for i in range(spec.replicas)]
        if spec.replicas > 1 and options.mux == "service":
            out[f"{spec.name} (mux service)"] = [(spec.name, "mux")]
    return out


def group_label(group: str, members: list[str]) -> str:
    """How notices name a collocation group (``cluster_slots``'s key for it)."""
    return f"group {group} ({', '.join(members)})"


def publish(r: redis.Redis, rec: SessionRecord, manifest: Manifest, ttl_ms: int) -> None:
    """Create every work stream and its group, then make the session visible to workers."""
    keys = rec.keys()
    for spec in streamed_nodes(manifest, bool(rec.settings.get("aovs"))):
        for s in work_streams(keys, spec):
            ensure_group(r, s, GROUP)
    ensure_group(r, keys.tiles, GROUP)
    ensure_group(r, keys.tile_results, "coordinator")  # exists before renderers reply (NOMKSTREAM)
    r.set(keys.record, sign(json.dumps(asdict(rec)).encode()), px=ttl_ms)
    r.hset(SESSIONS, rec.session, rec.network)


def after_failover(r: redis.Redis, rec_keys: SessionKeys, manifest: Manifest, aovs: bool) -> str | None:
    """After a Redis Cluster failover (replication is asynchronous: the new master may lack writes
    the old one acknowledged): work streams or groups it lost are created again, empty (their
    callers send unanswered bundles again, distribution/channel.py). Returns why the frame cannot go
    on, a control key it lost, or None."""
    for spec in streamed_nodes(manifest, aovs):
        for s in work_streams(rec_keys, spec):
            ensure_group(r, s, GROUP)
    lost = [k for k in (rec_keys.record, rec_keys.tiles, rec_keys.tile_results) if not r.exists(k)]
    if lost:
        return (f"a Redis Cluster failover lost writes Redis had acknowledged ({', '.join(lost)} gone); "
                "the frame is abandoned")
    return None


def read(r: redis.Redis, session: str) -> SessionRecord | None:
    """The session's record, or None if it is gone; raises ClusterError if it is malformed."""
    raw = r.get(SessionKeys(session).record)
    if raw is None:
        return None
    if len(raw) > MAX_RECORD:
        raise ClusterError(f"session {session}: record of {len(raw)} bytes exceeds {MAX_RECORD}")
    try:
        raw = bytes(verify(raw, f"session {session}"))
    except IntegrityError as exc:
        raise ClusterError(str(exc)) from None
    try:
        doc = json.loads(raw)
        rec = SessionRecord(**doc)
    except (ValueError, TypeError) as exc:
        raise ClusterError(f"session {session}: malformed record ({exc})") from None
    if rec.session != session:
        raise ClusterError(f"session {session}: record names session {rec.session!r}")
    try:
        rec.parsed_manifest()
        rec.render_settings()
        rec.cluster_options()
    except (LightnetError, TypeError) as exc:
        raise ClusterError(f"session {session}: {exc}") from None
    return rec


def ready_report(doc: dict) -> bytes:
    """A setup report for the session's ready hash (signed when a cluster key is set)."""
    return sign(json.dumps(doc).encode())


def read_ready(field: str, raw: bytes) -> dict | str:
    """A setup report from the ready hash, or why it cannot be trusted (forged, unsigned, malformed)."""
    try:
        if len(raw) > MAX_REPORT:
            raise ValueError(f"{len(raw)} bytes")
        doc = json.loads(bytes(verify(raw, f"ready report {field}")))
        if not isinstance(doc, dict):
            raise ValueError("not a JSON object")
        return doc
    except (IntegrityError, ValueError) as exc:
        return str(exc)


def make_record(session: str, manifest: Manifest, scene_digest: str, settings: RenderSettings,
                options: ClusterOptions) -> SessionRecord:
    return SessionRecord(session, manifest.name, manifest.raw, scene_digest, asdict(settings),
                         asdict(options), time.time())


def end(r: redis.Redis, session: str) -> None:
    """Remove a session's keys; its dead-letter stream stays DEAD_LETTERS_KEPT_S for inspection."""
    keys = SessionKeys(session)
    r.hdel(SESSIONS, session)
    batch = []
    # control and data keys (keys.py); on a Redis Cluster scan_iter visits every master, and UNLINK
    # of keys in several slots is split by slot by the client
    for k in r.scan_iter(match=keys.pattern, count=500):
        if k.decode() == keys.dead:
            r.expire(k, DEAD_LETTERS_KEPT_S)
        else:
            batch.append(k)
        if len(batch) >= 500:
            r.unlink(*batch)
            batch = []
    if batch:
        r.unlink(*batch)
