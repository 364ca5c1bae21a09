"""Render jobs in Redis: records, the priority queue, leases, finished tiles and events.

A job lives under ``ln:{jobs}:job:ID`` (a hash), its finished tiles under ``ln:{jobs}:job:ID:tiles``
(tile index -> the encoded tile), its events under ``ln:{jobs}:job:ID:events`` (a stream whose ids are
the SSE event ids). Queued jobs wait in ``ln:{jobs}:queue`` (a sorted set: higher priority first, then
first come). Every job key has the hash tag ``{jobs}``, one Redis Cluster slot, since the scripts
below move a job between the queue, the running set and its lease in one step. A coordinator that
takes a job holds its lease ``ln:{jobs}:job:ID:lease`` and renews it;
when the lease expires (the coordinator died) any coordinator re-queues the job, and whoever takes
it next renders only the tiles not yet stored. Every write a driving coordinator makes checks, in
the same Lua script, that it still holds the lease and that the job is still active, so a
cancelled job cannot be brought back by a late tile.

This module is the job logic only; the HTTP app (services/coordinator) and the CLI call it.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import hmac
import json
import logging
import math
import re
import time
import uuid
from dataclasses import asdict, dataclass, field
from typing import Callable

import redis

from ..distribution import integrity, keys, slots
from ..distribution.keys import JobKeys
from ..errors import LightnetError, LimitError, RequestError
from ..network.manifest import Manifest, parse_manifest
from ..cluster import auto_placement, cost_model, session
from .limits import Limits

STATES = ("queued", "setup", "rendering", "done", "failed", "cancelled")
ACTIVE = ("queued", "setup", "rendering")
TERMINAL = ("done", "failed", "cancelled")
KEEP_S = 7 * 24 * 3600        # finished jobs stay listed this long
KEEP_CANCELLED_S = 24 * 3600
MAX_EVENTS = 50000
PRIORITY_RANGE = (-100, 100)
# A job's name and metadata (issue 24): a label and a flat map of strings to filter jobs by, kept in
# the spec so the record's signature covers them.
NAME_MAX = 200
METADATA_MAX_ENTRIES, METADATA_KEY_MAX, METADATA_VALUE_MAX = 32, 64, 256
LIST_LIMIT_DEFAULT, LIST_LIMIT_MAX = 100, 1000
# The one form of a job id (``create`` makes them). Ids read from Redis (the queue, the running set,
# the index) are checked against it before they name a key or a file: whoever can write to the
# Redis could otherwise queue ``../../x`` and have a coordinator write outside its data directory.
JOB_ID = re.compile(r"j-[0-9a-f]{16}")
log = logging.getLogger("lightnet.jobs")


def valid_job_id(jid) -> bool:
    """Whether ``jid`` is a job id as ``JobStore.create`` makes them (``j-`` and 16 hex digits)."""
    return isinstance(jid, str) and JOB_ID.fullmatch(jid) is not None


def check_job_id(jid) -> str:
    """``jid`` if it is a valid job id, else a LightnetError naming it (cut short)."""
    if not valid_job_id(jid):
        raise LightnetError(f"job id: expected j- and 16 hex digits, got {str(jid)[:40]!r}")
    return jid


def record_signature(jid: str, spec: str, score: str) -> str:
    """With a cluster key, the HMAC-SHA256 (hex) binding a job record's id, spec and queue place;
    '' without one. A record whose signature does not match is not a job (``JobStore.raw``)."""
    key = integrity.cluster_key()
    if key is None:
        return ""
    return hmac.new(key, b"job\n" + "\n".join((jid, spec, score)).encode(), hashlib.sha256).hexdigest()


@dataclass
class JobSpec:
    """What was asked for; fixed once the job is queued."""

    scene: str                   # scene hash in the scene store (the resolution is the scene's)
    network: str                 # the manifest's name
    manifest: dict               # the manifest document, re-validated by every worker
    spp: int = 16
    seed: int = 0
    width: int = 0
    height: int = 0
    tile_size: int = 32
    aovs: bool = False
    placement: str = "manifest"  # manifest | cluster (every node on the lightop workers)
    priority: int = 0
    nodes: list = field(default_factory=list)
    name: str = ""               # a label (<= NAME_MAX chars), for people and ?name= filters
    metadata: dict = field(default_factory=dict)  # flat str -> str (check_labels), ?meta.KEY=VALUE filters
    requeued_from: str = ""      # the failed or cancelled job this one was requeued from

    def parsed_manifest(self) -> Manifest:
        doc = self.manifest
        if self.placement == "cluster":
            doc = {**doc, "nodes": {n: {**nd, "placement": "cluster"} for n, nd in doc["nodes"].items()}}
        return parse_manifest(doc, source=f"job network {self.network}")


def check_labels(name: str, metadata: dict) -> None:
    """A job's ``name`` and ``metadata`` within their bounds (RequestError naming the field)."""
    def refuse(f: str, problem: str) -> None:
        raise RequestError(f, [problem], f"{f}: {problem}")

    if not isinstance(name, str):
        refuse("name", f"must be a string, got {type(name).__name__}")
    if len(name) > NAME_MAX:
        refuse("name", f"at most {NAME_MAX} characters, got {len(name)}")
    if not isinstance(metadata, dict):
        refuse("metadata", f"must be a map of strings to strings, got {type(metadata).__name__}")
    if len(metadata) > METADATA_MAX_ENTRIES:
        refuse("metadata", f"at most {METADATA_MAX_ENTRIES} entries, got {len(metadata)}")
    for k, v in metadata.items():
        if not isinstance(k, str) or not 1 <= len(k) <= METADATA_KEY_MAX:
            refuse("metadata", f"keys are strings of 1 to {METADATA_KEY_MAX} characters, got {str(k)[:80]!r}")
        if not isinstance(v, str) or len(v) > METADATA_VALUE_MAX:
            refuse(f"metadata.{k}", f"values are strings of at most {METADATA_VALUE_MAX} characters")


def _encode_cursor(score: float, jid: str) -> str:
    return base64.urlsafe_b64encode(json.dumps([score, jid]).encode()).decode().rstrip("=")


def _decode_cursor(cursor: str) -> tuple[float, str]:
    """A ``next_cursor`` back into (index score, job id); RequestError naming ``cursor`` if it is not one."""
    try:
        score, jid = json.loads(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)))
        if (isinstance(score, (int, float)) and not isinstance(score, bool) and math.isfinite(score)
                and valid_job_id(jid)):
            return float(score), jid
    except (ValueError, TypeError, binascii.Error):
        pass
    raise RequestError("cursor", ["not a cursor from a previous page's next_cursor"],
                       "cursor: not a cursor from a previous page's next_cursor")


def graph(m: Manifest) -> list[dict]:
    """The nodes of a manifest in dependency order, as the API shows them."""
    # a sharded node's spec counts replicas x shards slots: shown apart, as the manifest gives them
    return [{"name": n, "op": s.op, "inputs": list(s.inputs), "placement": s.placement,
             "replicas": s.replicas // s.shards, "shards": s.shards,
             "params": s.params} for n, s in ((n, m.nodes[n]) for n in m.order())]


_SET_STATE = """
-- KEYS: record, events, lease, tiles; ARGV: owner ('' = anyone), state, reason, maxlen, now, then field/value pairs
local st = redis.call('HGET', KEYS[1], 'state')
if not st then return -1 end
if st == 'done' or st == 'failed' or st == 'cancelled' then return 0 end
if ARGV[1] ~= '' and redis.call('GET', KEYS[3]) ~= ARGV[1] then return -2 end
redis.call('HSET', KEYS[1], 'state', ARGV[2], 'reason', ARGV[3])
for i = 6, #ARGV, 2 do redis.call('HSET', KEYS[1], ARGV[i], ARGV[i + 1]) end
local total = tonumber(redis.call('HGET', KEYS[1], 'tiles_total') or '0')
local done = redis.call('HLEN', KEYS[4])
if ARGV[2] == 'done' then done = total end
local ev = {state = ARGV[2], tiles_done = done, tiles_total = total, at = tonumber(ARGV[5])}
if ARGV[3] ~= '' then ev.reason = ARGV[3] end
redis.call('XADD', KEYS[2], 'MAXLEN', '~', ARGV[4], '*', 'e', 'state', 'd', cjson.encode(ev))
return 1
"""

_STORE_TILE = """
-- KEYS: record, tiles, events, lease; ARGV: owner, index, blob, maxlen, event json
if redis.call('GET', KEYS[4]) ~= ARGV[1] then return -2 end
if redis.call('HGET', KEYS[1], 'state') ~= 'rendering' then return -1 end
redis.call('HSET', KEYS[2], ARGV[2], ARGV[3])
local n = redis.call('HLEN', KEYS[2])
local ev = cjson.decode(ARGV[5])
ev.done = n
redis.call('XADD', KEYS[3], 'MAXLEN', '~', ARGV[4], '*', 'e', 'tile', 'd', cjson.encode(ev))
return n
"""

_CREATE = """
-- KEYS: queue, index, record, events; ARGV: max queued, id, score, now, maxlen, event json, then field/value pairs
-- -1 when queued, else the queue's length (full)
local n = redis.call('ZCARD', KEYS[1])
if n >= tonumber(ARGV[1]) then return n end
for i = 7, #ARGV, 2 do redis.call('HSET', KEYS[3], ARGV[i], ARGV[i + 1]) end
redis.call('XADD', KEYS[4], 'MAXLEN', '~', ARGV[5], '*', 'e', 'state', 'd', ARGV[6])
redis.call('ZADD', KEYS[2], ARGV[4], ARGV[2])
redis.call('ZADD', KEYS[1], ARGV[3], ARGV[2])
return -1
"""

_CLAIM = """
-- KEYS: queue, running; ARGV: owner, lease ms, job key prefix, lease suffix (keys.py)
local ids = redis.call('ZRANGE', KEYS[1], 0, 0)
if #ids == 0 then return false end
local id = ids[1]
redis.call('ZREM', KEYS[1], id)
redis.call('SADD', KEYS[2], id)
redis.call('SET', ARGV[3] .. id .. ARGV[4], ARGV[1], 'PX', ARGV[2])
return id
"""

_RELEASE = """
-- KEYS: lease, running, record; ARGV: owner, id
-- Only the lease holder (or anyone, once no one holds it) may let go, and an active job stays in
-- the running set so recover() queues it again: a coordinator that lost its lease while stalled
-- must not take the job away from the one that took it over.
local holder = redis.call('GET', KEYS[1])
if holder and holder ~= ARGV[1] then return 0 end
if holder then redis.call('DEL', KEYS[1]) end
local st = redis.call('HGET', KEYS[3], 'state')
if st == 'queued' or st == 'setup' or st == 'rendering' then return 0 end
redis.call('SREM', KEYS[2], ARGV[2])
return 1
"""

_RECOVER = """
-- KEYS: running, queue, lease, record; ARGV: id
if redis.call('EXISTS', KEYS[3]) == 1 then return 0 end
if redis.call('SREM', KEYS[1], ARGV[1]) == 0 then return 0 end
local st = redis.call('HGET', KEYS[4], 'state')
if st == 'queued' or st == 'setup' or st == 'rendering' then
  redis.call('ZADD', KEYS[2], redis.call('HGET', KEYS[4], 'score'), ARGV[1])
  redis.call('HSET', KEYS[4], 'state', 'queued')
  return 1
end
return 0
"""


_REPRIORITIZE = """
-- KEYS: queue, record; ARGV: id, old score, new score, spec, sig
-- only while the job is still queued at the place it was read at (no claim or change in between);
-- ZADD XX CH is 0 when it is no longer in the queue (claimed): no ZSCORE, which the ACL lacks
if redis.call('HGET', KEYS[2], 'state') ~= 'queued' or redis.call('HGET', KEYS[2], 'score') ~= ARGV[2] then return 0 end
if ARGV[2] == ARGV[3] then return 1 end
if redis.call('ZADD', KEYS[1], 'XX', 'CH', ARGV[3], ARGV[1]) == 0 then return 0 end
redis.call('HSET', KEYS[2], 'spec', ARGV[4], 'score', ARGV[3], 'sig', ARGV[5])
return 1
"""


class JobStore:
    """Jobs in one Redis; every method is safe to call from any coordinator process."""

    def __init__(self, r: redis.Redis):
        self.r = r
        self._create = r.register_script(_CREATE)
        self._set_state = r.register_script(_SET_STATE)
        self._store_tile = r.register_script(_STORE_TILE)
        self._claim = r.register_script(_CLAIM)
        self._recover = r.register_script(_RECOVER)
        self._release = r.register_script(_RELEASE)
        self._reprioritize = r.register_script(_REPRIORITIZE)
        # Told what this store did, for the process's metrics (the coordinator's metrics.py): ("submitted",
        # job id) per job queued, ("state", state) per state change it made, ("tile", job id) per tile kept.
        self.observer: Callable[[str, str], None] | None = None

    def _observe(self, what: str, value: str) -> None:
        if self.observer is not None:
            try:
                self.observer(what, value)
            except Exception:  # noqa: BLE001 - metrics must never fail a job
                log.exception("job metrics observer")

    # -- submitting and reading ------------------------------------------------------------------

    def create(self, spec: JobSpec, limits: Limits) -> str:
        """Queue a job; raises LimitError when the queue is full."""
        lo, hi = PRIORITY_RANGE
        if not lo <= spec.priority <= hi:
            raise LightnetError(f"priority: must be between {lo} and {hi}, got {spec.priority}")
        limits.check_spec(spec)
        jid = "j-" + uuid.uuid4().hex[:16]
        k = JobKeys(jid)
        seq = self.r.incr(keys.JOBS_SEQ)
        score = repr(-spec.priority * 2.0 ** 40 + seq)  # exact in a double: |priority| <= 100, seq < 2^40
        now = time.time()
        body = json.dumps(asdict(spec))
        record = {"spec": body, "state": "queued", "reason": "", "created": repr(now), "score": score,
                  "tiles_total": "0", "phases": "{}", "requests": "{}", "attempts": "[]", "session": "",
                  "sig": record_signature(jid, body, score)}
        event = json.dumps({"state": "queued", "tiles_done": 0, "tiles_total": 0, "at": now})
        args = [limits.max_queued_jobs, jid, score, repr(now), MAX_EVENTS, event]
        for f, v in record.items():
            args += [f, v]
        # the queue's length checked and the job queued in one script: concurrent submits cannot
        # both see room for one more
        queued = int(self._create(keys=[keys.JOBS_QUEUE, keys.JOBS_INDEX, k.record, k.events], args=args))
        if queued >= 0:
            raise LimitError("max_queued_jobs", "queue",
                             f"queue: {queued} jobs are queued, the limit max_queued_jobs = {limits.max_queued_jobs}")
        log.info("job %s: queued (network %s, %d spp, priority %d%s)", jid, spec.network, spec.spp, spec.priority,
                 f", requeued from {spec.requeued_from}" if spec.requeued_from else "", extra={"job": jid})
        self._observe("submitted", jid)
        return jid

    def raw(self, jid: str) -> dict[str, str] | None:
        """The job's record as strings, or None: no such job, an id of another form, or (with a
        cluster key) a record whose signature does not match (forged in Redis: not a job)."""
        if not valid_job_id(jid):
            return None
        h = self.r.hgetall(JobKeys(jid).record)
        if not h or b"spec" not in h:
            return None
        try:
            out = {k.decode(): v.decode() for k, v in h.items()}
        except UnicodeDecodeError:
            return None
        want = record_signature(jid, out["spec"], out.get("score", ""))
        if want and not hmac.compare_digest(want, out.get("sig", "")):
            log.warning("job %s: its record is unsigned or forged (LIGHTNET_CLUSTER_KEY is set); ignored", jid)
            return None
        return out

    def spec(self, h: dict[str, str]) -> JobSpec:
        """The ``JobSpec`` of a record (``raw``); a LightnetError if it is not one."""
        try:
            doc = json.loads(h["spec"])
            return JobSpec(**doc)
        except (ValueError, TypeError) as exc:
            raise LightnetError(f"job record: its spec is not a job spec ({str(exc)[:200]})") from None

    def get(self, jid: str) -> dict | None:
        """The job as the API shows it (see docs/http-api.md), or None if unknown."""
        h = self.raw(jid)
        if h is None:
            return None
        try:
            spec = self.spec(h)
        except LightnetError:
            return None
        state = h["state"]
        total = int(h.get("tiles_total") or 0)
        done = total if state == "done" else int(self.r.hlen(JobKeys(jid).tiles))
        requests = json.loads(h.get("requests") or "{}")
        # node -> its measured (or stored) cost; an entry that is not one is left out (anyone may write Redis)
        cost = {k: c.as_dict() for k, c in cost_model.parse(h.get("cost")).items()}
        chosen = auto_placement.parse_record(h.get("chosen"))   # placement: auto, as the session chose it
        nodes = [{**n, "requests": int(requests.get(n["name"], 0)), "cost": cost.get(n["name"]),
                  "chosen": chosen.get(n["name"])} for n in spec.nodes]
        out = next((n["name"] for n in spec.nodes if n.get("output")), None)
        return {"id": jid, "state": state, "reason": h.get("reason") or None, "scene": spec.scene,
                "network": spec.network, "spp": spec.spp, "seed": spec.seed, "width": spec.width,
                "height": spec.height, "tile_size": spec.tile_size, "aovs": spec.aovs,
                "placement": spec.placement, "priority": spec.priority,
                "created": float(h["created"]), "started": float(h["started"]) if h.get("started") else None,
                "finished": float(h["finished"]) if h.get("finished") else None,
                "tiles": {"done": done, "total": total}, "phases": json.loads(h.get("phases") or "{}"),
                "nodes": [{k: v for k, v in n.items() if k != "output"} for n in nodes],
                "output": out or spec.manifest.get("output", ""),
                "layers": [n["name"] for n in spec.nodes] if spec.aovs else [],
                "attempts": json.loads(h.get("attempts") or "[]"), "session": h.get("session") or None,
                "name": spec.name, "metadata": dict(spec.metadata), "requeued_from": spec.requeued_from or None}

    def list(self, state: str | None = None, limit: int = 50) -> list[dict]:
        """Newest first; jobs whose record expired drop out of the index here."""
        return self.page(state, limit)[0]

    def page(self, state: str | None = None, limit: int = LIST_LIMIT_DEFAULT, cursor: str | None = None,
             name: str | None = None, meta: dict[str, str] | None = None) -> tuple[list[dict], str | None]:
        """One page of jobs, newest first, and the cursor of the next (None after the last).

        The cursor names the last job shown by its place in the index (created time, then id), so a
        page after it is the same however many jobs were added since. ``name`` and ``meta`` keep
        the jobs of that name and with every one of those metadata values."""
        if not 1 <= limit <= LIST_LIMIT_MAX:
            raise RequestError("limit", [f"must be between 1 and {LIST_LIMIT_MAX}"],
                               f"limit: must be between 1 and {LIST_LIMIT_MAX}, got {limit}")
        after = _decode_cursor(cursor) if cursor else None
        top = repr(after[0]) if after else "+inf"
        out, gone, offset, last = [], [], 0, None
        while len(out) < limit:
            # ZRANGE BYSCORE REV (the coordinator's ACL allows zrange, docs/security.md): max first
            batch = self.r.zrange(keys.JOBS_INDEX, top, "-inf", desc=True, byscore=True, offset=offset, num=200,
                                  withscores=True)
            if not batch:
                last = None
                break
            offset += len(batch)
            for raw, score in batch:
                jid = raw.decode(errors="replace")
                # equal scores come in reverse id order: those at the cursor's time already shown
                # are the ids from the cursor's up
                if after and score == after[0] and jid >= after[1]:
                    continue
                j = self.get(jid) if valid_job_id(jid) else None
                if j is None:
                    gone.append(raw)
                    continue
                if ((state is None or j["state"] == state) and (name is None or j["name"] == name)
                        and all(j["metadata"].get(k) == v for k, v in (meta or {}).items())):
                    out.append(j)
                    last = (score, jid)
                    if len(out) >= limit:
                        break
        if gone:
            self.r.zrem(keys.JOBS_INDEX, *gone)
        return out, (_encode_cursor(*last) if last and len(out) >= limit else None)

    def counts(self, newest: int = 1000) -> dict[str, int]:
        """Jobs by state over the ``newest`` listed jobs (one round trip; bounded however many are
        listed: older ones have all but surely finished)."""
        c = {s: 0 for s in STATES}
        ids = [i.decode(errors="replace") for i in self.r.zrevrange(keys.JOBS_INDEX, 0, newest - 1)]
        ids = [i for i in ids if valid_job_id(i)]
        p = self.r.pipeline(transaction=False)
        for jid in ids:
            p.hget(JobKeys(jid).record, "state")
        for st in p.execute() if ids else []:
            if st is not None and st.decode() in c:
                c[st.decode()] += 1
        return c

    # -- driving (the coordinator that holds the lease) ------------------------------------------

    def requeue(self, jid: str, limits: Limits) -> str | None:
        """A new queued job with the spec (name, metadata) of failed or cancelled ``jid`` and
        ``requeued_from`` naming it; None if ``jid`` is in another state (or unknown)."""
        h = self.raw(jid)
        if h is None or h["state"] not in ("failed", "cancelled"):
            return None
        spec = self.spec(h)
        spec.requeued_from = jid
        return self.create(spec, limits)

    def set_priority(self, jid: str, priority: int) -> bool:
        """Move a queued job to ``priority`` (its place among equals kept: the same arrival number);
        False if it is no longer queued. The spec, queue score and signature change in one script."""
        lo, hi = PRIORITY_RANGE
        if isinstance(priority, bool) or not isinstance(priority, int) or not lo <= priority <= hi:
            raise RequestError("priority", [f"must be an integer between {lo} and {hi}"],
                               f"priority: must be an integer between {lo} and {hi}, got {str(priority)[:40]}")
        h = self.raw(jid)
        if h is None or h["state"] != "queued":
            return False
        spec = self.spec(h)
        old = float(h["score"])
        seq = old + spec.priority * 2.0 ** 40   # the arrival number create() folded in
        spec.priority = priority
        body = json.dumps(asdict(spec))
        score = repr(-priority * 2.0 ** 40 + seq)
        k = JobKeys(jid)
        return bool(self._reprioritize(keys=[keys.JOBS_QUEUE, k.record],
                                       args=[jid, h["score"], score, body, record_signature(jid, body, score)]))

    def claim(self, owner: str, lease_ms: int) -> str | None:
        """Take the first queued job (highest priority, then oldest) and its lease."""
        while True:
            raw = self._claim(keys=[keys.JOBS_QUEUE, keys.JOBS_RUNNING],
                              args=[owner, lease_ms, keys.JOB_PREFIX, keys.LEASE_SUFFIX])
            if not raw:
                return None
            jid = raw.decode(errors="replace")
            if valid_job_id(jid):
                return jid
            # not a job id (written into the queue by someone else): dropped, never a key or a path
            log.warning("job queue: dropped an entry that is not a job id: %r", jid[:80])
            p = self.r.pipeline(transaction=False)
            p.srem(keys.JOBS_RUNNING, raw)
            p.delete(keys.JOB_PREFIX.encode() + raw + keys.LEASE_SUFFIX.encode())
            p.execute()

    def renew(self, jid: str, owner: str, lease_ms: int) -> bool:
        """Extend the job's lease if ``owner`` still holds it (as a worker renews a replica slot)."""
        return slots.renew_all(self.r, [JobKeys(jid).lease], owner, lease_ms)[0]

    def release(self, jid: str, owner: str) -> None:
        """Let go of a job ``owner`` no longer drives: its lease if still ``owner``'s, its place in
        the running set only if it has ended (an active one is queued again by ``recover``)."""
        k = JobKeys(jid)
        self._release(keys=[k.lease, keys.JOBS_RUNNING, k.record], args=[owner, jid])

    def drop(self, jid: str) -> None:
        """Forget a queue or running entry that names no valid job record (its lease too)."""
        p = self.r.pipeline(transaction=False)
        p.zrem(keys.JOBS_QUEUE, jid)
        p.srem(keys.JOBS_RUNNING, jid)
        p.delete(JobKeys(jid).lease)
        p.execute()

    def hand_back(self, jid: str, owner: str) -> bool:
        """Shutting down: put a job ``owner`` drives back in the queue at its old place, so another
        coordinator (or this one, restarted) resumes it at once, redoing only its unfinished tiles.
        Not while another coordinator holds its lease (ours expired and it took the job over)."""
        self.release(jid, owner)
        return self._requeue(jid, "its coordinator shut down; queued again")

    def recover(self) -> list[str]:
        """Re-queue running jobs whose lease expired (their coordinator died)."""
        ids = [i.decode(errors="replace") for i in self.r.smembers(keys.JOBS_RUNNING)]
        bad = [i for i in ids if not valid_job_id(i)]
        if bad:
            log.warning("running jobs: dropped %d entries that are not job ids", len(bad))
            self.r.srem(keys.JOBS_RUNNING, *bad)
        return [jid for jid in ids if valid_job_id(jid)
                and self._requeue(jid, "its coordinator stopped renewing the lease; queued again")]

    def _requeue(self, jid: str, reason: str) -> bool:
        """Queue a running job without a lease again at its old place (if it is still active), with
        a state event saying ``reason``."""
        k = JobKeys(jid)
        if not self._recover(keys=[keys.JOBS_RUNNING, keys.JOBS_QUEUE, k.lease, k.record], args=[jid]):
            return False
        self.event(jid, "state", {"state": "queued", "reason": reason, "at": time.time()})
        log.info("job %s: queued (%s)", jid, reason, extra={"job": jid})
        return True

    def set_state(self, jid: str, state: str, owner: str = "", reason: str = "", **fields) -> int:
        """Move an active job to ``state`` (1), or not: unknown (-1), already finished (0), lease lost (-2)."""
        k = JobKeys(jid)
        args = [owner, state, reason, MAX_EVENTS, repr(time.time())]
        for f, v in fields.items():
            args += [f, v if isinstance(v, str) else json.dumps(v)]
        got = int(self._set_state(keys=[k.record, k.events, k.lease, k.tiles], args=args))
        if got == 1:   # one line per state change (docs/deploy.md); a failure also shows at WARNING
            log.log(logging.WARNING if state == "failed" else logging.INFO, "job %s: %s%s", jid, state,
                    f" ({reason[:500]})" if reason else "", extra={"job": jid})
            self._observe("state", state)
        return got

    def store_tile(self, jid: str, owner: str, index: int, blob: bytes, event: dict) -> int:
        """Keep a finished tile; the number of tiles now done, or < 0 if the job is no longer ours."""
        k = JobKeys(jid)
        n = int(self._store_tile(keys=[k.record, k.tiles, k.events, k.lease],
                                 args=[owner, index, blob, MAX_EVENTS, json.dumps(event)]))
        if n >= 0:
            self._observe("tile", jid)
        return n

    def tile_indices(self, jid: str) -> set[int]:
        return {int(i) for i in self.r.hkeys(JobKeys(jid).tiles)}

    def iter_tiles(self, jid: str, batch: int = 16):
        """The job's stored tiles one by one (HSCAN, ``batch`` a round trip): a reader holds one
        batch, not every tile of a 4096 x 4096 job at once (``tiles``)."""
        for _, blob in self.r.hscan_iter(JobKeys(jid).tiles, count=batch):
            yield blob

    def tiles(self, jid: str) -> dict[int, bytes]:
        return {int(i): v for i, v in self.r.hgetall(JobKeys(jid).tiles).items()}

    def update(self, jid: str, **fields) -> None:
        self.r.hset(JobKeys(jid).record, mapping={f: v if isinstance(v, str) else json.dumps(v)
                                                  for f, v in fields.items()})

    def finished(self, jid: str, keep_s: int = KEEP_S) -> None:
        """After ``done``/``failed``/``cancelled``: drop the tiles (a finished image is on disk) and
        the lease, leave the running set, keep the record and events ``keep_s`` seconds."""
        k = JobKeys(jid)
        p = self.r.pipeline(transaction=False)
        p.delete(k.tiles)   # one key a command: a Redis Cluster's pipeline takes no multi-key DEL
        p.delete(k.lease)
        p.srem(keys.JOBS_RUNNING, jid)
        p.expire(k.record, keep_s)
        p.expire(k.events, keep_s)
        p.execute()

    # -- events ----------------------------------------------------------------------------------

    def event(self, jid: str, kind: str, data: dict) -> None:
        self.r.xadd(JobKeys(jid).events, {"e": kind, "d": json.dumps(data)}, maxlen=MAX_EVENTS, approximate=True)

    def _event_fields(self, jid: str, batch: int = 1000):
        """The fields of the job's events, oldest first, ``batch`` a round trip (up to MAX_EVENTS tiles)."""
        start = "-"
        while True:
            got = self.r.xrange(JobKeys(jid).events, min=start, max="+", count=batch)
            for _, f in got:
                yield f
            if len(got) < batch:
                return
            start = b"(" + got[-1][0]

    def logs(self, jid: str) -> list[dict]:
        """The job's warnings and errors, oldest first, from its events: the session's notices (a
        node short of workers, a worker lost, unusable tile results) and every state change with
        a reason (failed: an error; cancelled, queued again after its coordinator stopped: a
        warning), each with the coordinator that drove the attempt and, for a notice naming a
        network node, the node and the workers whose setup reports held its replicas."""
        out, coordinator = [], None
        for f in self._event_fields(jid):
            kind = f.get(b"e", b"").decode(errors="replace")
            try:
                d = json.loads(f.get(b"d", b"{}"))
            except ValueError:
                continue
            if not isinstance(d, dict):
                continue
            if kind == "attempt":
                coordinator = d.get("coordinator") or coordinator
            elif kind == "notice" or (kind == "state" and d.get("reason")):
                level = "error" if d.get("state") == "failed" else "warning"
                msg = d.get("message") if kind == "notice" else f"{d.get('state')}: {d.get('reason')}"
                workers = d.get("workers") if isinstance(d.get("workers"), list) else []
                out.append({"at": float(d.get("at") or 0.0), "level": level, "message": str(msg)[:4000],
                            "coordinator": str(d.get("coordinator") or coordinator or "") or None,
                            "node": str(d["node"]) if d.get("node") else None,
                            "workers": [str(w) for w in workers]})
        return out

    # -- cancelling ------------------------------------------------------------------------------

    def cancel(self, jid: str, reason: str = "cancelled by request") -> bool:
        """Cancel an active job: its session ends at once (workers drop its bundles), its tiles go.

        Returns False if the job had already finished (nothing changes)."""
        k = JobKeys(jid)
        if self.set_state(jid, "cancelled", reason=reason, finished=repr(time.time())) != 1:
            return False
        self.r.zrem(keys.JOBS_QUEUE, jid)
        sid = self.r.hget(k.record, "session")
        if sid:
            end_session(self.r, sid.decode())
        self.finished(jid, KEEP_CANCELLED_S)
        return True


def end_session(r: redis.Redis, sid: str) -> None:
    """End a job's cluster session (idempotent): workers leave it, its keys go."""
    r.hdel(keys.SESSION_JOBS, sid)
    session.end(r, sid)
