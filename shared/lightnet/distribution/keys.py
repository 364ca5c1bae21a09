"""The names of every Redis key lightnet uses; one place, so two sessions can never collide.

Everything of a session lives under ``ln:{session}:``; a session id starts with the network name
and ends with a random suffix, so two networks (or two renders of one) never share a stream.

The braces are Redis Cluster hash tags (only the part between the first ``{`` and ``}`` picks a
key's slot), so the same names serve one Redis and a Redis Cluster (docs/architecture.md, "Past one
Redis"): a session's control keys ``ln:{SID}:...`` share one slot (its Lua scripts and multi-key
commands touch them together); its data keys, the work streams, reply streams and blobs that carry
nearly every byte, have a tag of their own each, ``ln:{SID:n:NODE:r0}``, and spread over the masters.
Every key of a session matches ``SessionKeys.pattern``. The job store's keys share the ``{jobs}`` slot.
"""

from __future__ import annotations

ROOT = "ln"
GROUP = "g"          # the consumer group on every work stream
SESSIONS = f"{ROOT}:sessions"        # hash: session id -> network name (workers poll it)
SCENES = f"{ROOT}:scene"             # ln:scene:{sha256} -> the scene files, stored once


# HTTP render jobs (jobs/store.py). One hash slot for all of them, tag {jobs}: the store's scripts
# take a job from the queue into the running set and write its lease in one step.
JOBS_QUEUE = f"{ROOT}:{{jobs}}:queue"          # zset: job id -> score (priority, then arrival)
JOBS_INDEX = f"{ROOT}:{{jobs}}:index"          # zset: job id -> created (listing, newest first)
JOBS_RUNNING = f"{ROOT}:{{jobs}}:running"      # set: jobs some coordinator drives (or drove, if it died)
JOBS_SEQ = f"{ROOT}:{{jobs}}:seq"              # counter: arrival order
SESSION_JOBS = f"{ROOT}:{{jobs}}:sessions"     # hash: cluster session id -> job id
JOB_PREFIX = f"{ROOT}:{{jobs}}:job:"           # + job id: a job's record (JobKeys)
LEASE_SUFFIX = ":lease"                    # + to a job's record: its lease (JobKeys.lease; the claim script)


def scene(digest: str) -> str:
    return f"{SCENES}:{digest}"


def cost_model(scene_digest: str, network_digest: str) -> str:
    """A string (JSON, with a TTL): the last measured cost of each node of one network on one scene
    (cluster/cost_model.py). Under the job store's tag: the job runner reads and writes it."""
    return f"{ROOT}:{{jobs}}:cost:{scene_digest}:{network_digest}"


def worker_alive(kind: str, worker: str) -> str:
    return f"{ROOT}:worker:{kind}:{worker}"


class SessionKeys:
    """Key names of one session: control keys in the session's slot (``_k``), data keys spread by a
    tag of their own (``_data``; a new work stream goes there too)."""

    def __init__(self, session: str):
        self.session = session
        self.prefix = f"{ROOT}:{{{session}}}:"           # the control keys: tag {SID}
        self.data_prefix = f"{ROOT}:{{{session}:"        # the data keys: tag {SID:...}
        # SCAN pattern for every key of the session, control and data (not another session's:
        # the character after the id is } or :, and neither can be part of a session id)
        self.pattern = f"{ROOT}:{{{session}[}}:]*"
        self.record = self._k("session")      # the published network (manifest, placement, options)
        self.dead = self._k("dead")           # dead-letter stream
        self.tiles = self._k("tiles")
        self.tile_results = self._k("tile-results")
        self.ready = self._k("ready")         # hash: "node:replica" | "renderer:id" -> json report
        self.state = self._k("state")         # hash: phase flags set by the coordinator
        self.stats = self._k("stats")         # hash: "node:replica" -> json counters a serving worker publishes
        # hash: node -> a sharded photon map's split plan (codec message, a few kB; shard_router.py),
        # written by its replicas once built, read once by each caller's mux to route by position
        self.shard_plans = self._k("shard-plans")
        self.replies = self.data_prefix + "reply:"   # every reply stream's name starts so (a host checks reply_to)
        self.all_blobs = self.data_prefix + "blob:"  # every shared request bundle's name starts so

    def _k(self, *parts: str) -> str:
        return self.prefix + ":".join(parts)

    def _data(self, *parts: str) -> str:
        """A data key: its own hash tag ``{SID:parts}``, so in a Redis Cluster it may live on any master."""
        return self.data_prefix + ":".join(parts) + "}"

    def replica(self, node: str, r: int) -> str:
        return self._data("n", node, f"r{r}")

    def shared(self, node: str) -> str:
        return self._data("n", node, "shared")

    def mux_in(self, node: str) -> str:
        return self._data("n", node, "mux")

    def shard(self, node: str, j: int) -> str:
        """Searches for shard ``j`` of a sharded photon map (distribution/shard_router.py)."""
        return self._data("n", node, f"s{j}")

    def slot(self, node: str, r: int | str) -> str:
        return self._k("slot", node, str(r))

    def group_slot(self, group: str, r: int) -> str:
        # its own prefix: a group may be named like a node, and its slot must not be that node's
        return self._k("gslot", group, str(r))

    def reply(self, caller: str) -> str:
        return self.replies + caller + "}"

    def blobs(self, caller: str) -> str:
        """Prefix of a caller's shared request bundles (blobs.py): one slot per caller, so the
        caller's batch UNLINK of its spent blobs stays in one slot."""
        return self.all_blobs + caller + "}:"

    def setup_next(self, node: str) -> str:
        return self._k("setup", node, "next")

    def setup_claims(self, node: str) -> str:
        return self._k("setup", node, "claims")

    def setup_results(self, node: str) -> str:
        return self._k("setup", node, "results")

    def setup_round(self, node: str, rnd: int, what: str) -> str:
        """Round ``rnd`` > 0 of a setup in rounds (``what``: next, claims, results); round 0 uses
        the three names above."""
        return self._k("setup", node, f"r{rnd}", what)

    def setup_build(self, node: str) -> str:   # hash: round -> "worker|time" of the replica building
        return self._k("setup", node, "build")

    def setup_state(self, node: str) -> str:   # hash: round -> the built state (codec message)
        return self._k("setup", node, "state")

    def setup_progress(self) -> str:
        """Hash: ``node:r{round}`` -> json {node, stage, round, done, total} of a fanned-out setup's
        round, written by the replicas as tasks finish (fanout.py), read by the dispatcher for the
        job's setup events."""
        return self._k("setup-progress")


class JobKeys:
    """Key names of one HTTP render job."""

    def __init__(self, job_id: str):
        self.id = job_id
        self.record = JOB_PREFIX + job_id    # hash: the job's spec and state
        self.tiles = self.record + ":tiles"     # hash: tile index -> stored tile (tile_wire)
        self.events = self.record + ":events"   # stream: SSE events
        self.lease = self.record + LEASE_SUFFIX  # string, TTL: the coordinator driving it
