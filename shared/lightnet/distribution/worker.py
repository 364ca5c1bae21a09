"""The consumer-group loop every lightnet worker runs (LightOp hosts, muxes, renderers).

Guarantees, in Redis terms:
  * an entry is acknowledged (XACK) and deleted (XDEL) only after its reply was written (a failing
    write leaves it unacknowledged), so a worker that dies before replying leaves the entry
    pending, never lost; dead letters and their error replies go with the ack in one Lua script;
  * entries pending longer than ``idle_ms`` belong to a dead consumer: any worker reclaims them
    with XAUTOCLAIM and redoes them (live workers keep their own entries fresh with XCLAIM JUSTID,
    so slow work is not stolen);
  * an entry delivered ``max_deliveries`` times without success goes to the dead-letter stream
    with its reason, is acknowledged, and the worker carries on; undecodable input goes there
    at once (retrying cannot help).
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from contextlib import suppress
from dataclasses import dataclass
from typing import Callable

import redis

# PermanentError lives in errors.py; importable from here as before
from ..errors import PermanentError  # noqa: F401
from redis.crc import key_slot

from .keys import GROUP
from .link import Backoff, ConnectionErrors, RedisErrors, is_cluster, xautoclaim

log = logging.getLogger("lightnet.worker")

# Append entries, then ack and delete the work entry, atomically. A MULTI transaction would not do:
# Redis does not roll it back, so a failing XADD (say WRONGTYPE on the reply key) would still ack,
# and the bundle would be lost. In a script an error stops everything after it.
# Replies use NOMKSTREAM: their streams exist for the life of the caller (or session), so a reply
# that arrives after they were deleted is dropped instead of recreating a key nobody will delete.
# A stream the script may create (the dead-letter stream) gets an expiry when the session's record is
# gone: created after the session ended, it would otherwise stay forever.
#   KEYS[1] = work stream, KEYS[2] = the session record, KEYS[3..] = streams to append to
#   ARGV = group, entry id ('' = append only, no ack), expiry in s of a stream created without a
#          session (0: none), then per appended stream: maxlen, nomkstream (0/1), n fields, field, value, ...
# In a Redis Cluster these keys live in different slots, so there the script appends to one stream
# per call (with the record only where it shares that stream's slot) and the ack follows apart.
_ADD_THEN_ACK = """
local i = 4
local ended = tonumber(ARGV[3]) > 0 and redis.call('EXISTS', KEYS[2]) == 0
for k = 3, #KEYS do
  local args = {'XADD', KEYS[k]}
  if ARGV[i + 1] == '1' then args[#args + 1] = 'NOMKSTREAM' end
  for _, a in ipairs({'MAXLEN', '~', ARGV[i], '*'}) do args[#args + 1] = a end
  local nf = tonumber(ARGV[i + 2])
  i = i + 3
  for _ = 1, 2 * nf do
    args[#args + 1] = ARGV[i]
    i = i + 1
  end
  redis.call(unpack(args))
  if ended and redis.call('TTL', KEYS[k]) == -1 then redis.call('EXPIRE', KEYS[k], ARGV[3]) end
end
if ARGV[2] ~= '' then
  redis.call('XACK', KEYS[1], ARGV[1], ARGV[2])
  redis.call('XDEL', KEYS[1], ARGV[2])
end
return 1
"""
Reply = tuple[str, bytes] | None   # (stream, payload) to write before the ack, or nothing


# An idle reader wakes this often (to see new streams, or stop); every wake costs CPU on both ends.
IDLE_BLOCK_MS = 1000
# In a Redis Cluster a worker's streams (its own, the shared one, adopted siblings') sit in different
# slots, so one XREADGROUP cannot cover them: it blocks on one (the last that delivered) and polls the
# others without blocking; this shorter block bounds how late an entry on another stream is seen.
SPREAD_BLOCK_MS = 200
REPLY_MAXLEN = 10000
# A session's dead letters stay this long after it ends (for inspection), also one written after
# its end (which would otherwise live forever).
DEAD_LETTERS_KEPT_S = 24 * 3600


def dead_letter(stream: str, entry_id: bytes, reason: str, delivered: int, consumer: str, payload) -> dict:
    """The dead-letter stream entry for ``entry_id`` of ``stream`` (the payload if it is bytes of at most 1 MiB)."""
    entry = {"stream": stream, "id": entry_id, "reason": reason[:2000], "delivered": delivered,
             "consumer": consumer, "time": repr(time.time())}
    if isinstance(payload, bytes) and len(payload) <= 1 << 20:
        entry["payload"] = payload
    return entry


@dataclass
class Delivery:
    """One stream entry handed to a handler; ``delivered`` counts its deliveries so far."""

    stream: str
    entry_id: bytes
    fields: dict
    delivered: int = 1


class StreamWorker:
    """Reads ``streams()`` in the consumer group, runs ``handle`` on a thread pool, acks after replying."""

    def __init__(self, r: redis.Redis, consumer: str, streams: Callable[[], list[str]],
                 handle: Callable[[Delivery], Reply], dead_stream: str, threads: int = 1,
                 prefetch: int | None = None, idle_ms: int = 5000, max_deliveries: int = 3,
                 reclaim_streams: Callable[[], list[str]] | None = None,
                 on_dead: Callable[[Delivery, str], Reply] | None = None, name: str = "worker",
                 session_key: str | None = None):
        self.r = r
        self.consumer = consumer
        self.streams = streams
        self.reclaim_streams = reclaim_streams or streams
        self.handle = handle
        self.on_dead = on_dead
        self.dead_stream = dead_stream
        self.capacity = threads + (threads if prefetch is None else prefetch)
        self.idle_ms = idle_ms
        self.max_deliveries = max_deliveries
        self.session_key = session_key   # the session's record (DEAD_LETTERS_KEPT_S)
        self._add_then_ack = r.register_script(_ADD_THEN_ACK)
        self.cluster = is_cluster(r)   # streams in different slots: no command may name two (_read_spread)
        self._hot: str | None = None    # the stream the last spread read got entries from
        self.name = name
        self.backlog = 0          # XLEN of the first stream, refreshed by the maintenance loop
        self.done = 0
        self._inflight = 0
        self._working: dict[str, set[bytes]] = {}
        self._lock = threading.Condition()
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix=f"{name}-compute")
        self._threads = [threading.Thread(target=self._read_loop, name=f"{name}-read", daemon=True),
                         threading.Thread(target=self._maintain_loop, name=f"{name}-maint", daemon=True)]

    def start(self) -> "StreamWorker":
        for t in self._threads:
            t.start()
        return self

    def stop(self, wait: bool = True) -> None:
        self._stop.set()
        with self._lock:
            self._lock.notify_all()
        for t in self._threads:
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=3)
        self._pool.shutdown(wait=wait, cancel_futures=True)

    def fill(self) -> int:
        """The queue fill level piggybacked on replies: taken but unfinished, or the backlog."""
        return max(self._inflight, self.backlog)

    # -- reading -------------------------------------------------------------------------

    def _read_loop(self) -> None:
        backoff = Backoff()
        while not self._stop.is_set():
            with self._lock:
                free = self.capacity - self._inflight
                if free <= 0:
                    self._lock.wait(0.1)
                    continue
            streams = self.streams()
            if not streams:
                self._stop.wait(0.1)
                continue
            try:
                if self.cluster and len(streams) > 1:
                    resp = self._read_spread(streams, free)
                else:
                    # COUNT applies to each stream: split what we can take so we never hold more.
                    resp = self.r.xreadgroup(GROUP, self.consumer, {s: ">" for s in streams},
                                             count=max(1, free // len(streams)), block=IDLE_BLOCK_MS)
                backoff.reset()
            except ConnectionErrors + (redis.ResponseError,):  # NOGROUP: the streams are gone (Redis restarted)
                backoff.sleep(self._stop)
                continue
            for stream, entries in resp or ():
                stream = stream.decode() if isinstance(stream, bytes) else stream
                for eid, fields in entries:
                    self._submit(Delivery(stream, eid, fields or {}, 1))

    def _read_spread(self, streams: list[str], free: int) -> list:
        """The cluster form of one XREADGROUP over ``streams``: a non-blocking read of each but the
        hot one (the last to deliver, else the first: the worker's own), and if none had entries, a
        blocking read of the hot one. Every command names one stream, so one slot."""
        hot = self._hot if self._hot in streams else streams[0]
        count = max(1, free // len(streams))
        got = []
        for s in streams:
            if s != hot:
                got += self.r.xreadgroup(GROUP, self.consumer, {s: ">"}, count=count) or []
        if got:
            self._hot = got[0][0].decode() if isinstance(got[0][0], bytes) else got[0][0]
            return got
        return self.r.xreadgroup(GROUP, self.consumer, {hot: ">"}, count=count, block=SPREAD_BLOCK_MS) or []

    def _submit(self, d: Delivery) -> None:
        with self._lock:
            self._inflight += 1
            self._working.setdefault(d.stream, set()).add(d.entry_id)
        try:
            self._pool.submit(self._process, d)
        except RuntimeError:  # pool shut down: leave the entry pending for another worker
            self._forget(d)

    def _forget(self, d: Delivery) -> None:
        with self._lock:
            self._inflight -= 1
            self._working.get(d.stream, set()).discard(d.entry_id)
            self._lock.notify_all()

    # -- processing ----------------------------------------------------------------------

    def _process(self, d: Delivery) -> None:
        forgotten = False
        try:
            try:
                reply = self.handle(d)
            except Exception as exc:
                self._forget(d)
                forgotten = True
                if isinstance(exc, PermanentError):
                    self._dead_letter(d, str(exc))
                else:
                    self._failed(d, f"{type(exc).__name__}: {exc}")
                return
            self._commit(d, reply)
            self.done += 1
        except BaseException:
            log.exception("worker %s: unexpected failure on %s %s", self.name, d.stream, d.entry_id)
        finally:
            # Whatever happened, this worker stops holding the entry (keepalive, capacity); if it is
            # still pending in Redis it is reclaimed and redone after idle_ms.
            if not forgotten:
                self._forget(d)

    def _ack_with(self, d: Delivery, adds: list[tuple[str, int, bool, dict]]) -> None:
        """Append ``adds`` [(stream, maxlen, only_if_it_exists, fields)], then ack and delete ``d``:
        all or nothing."""
        def entry_args(add) -> list:
            _, maxlen, existing, fields = add
            out = [maxlen, "1" if existing else "0", len(fields)]
            for k, v in fields.items():
                out += [k, v]
            return out
        if not self.cluster:
            args: list = [GROUP, d.entry_id, DEAD_LETTERS_KEPT_S if self.session_key else 0]
            for add in adds:
                args += entry_args(add)
            self._add_then_ack(keys=[d.stream, self.session_key or d.stream] + [a[0] for a in adds], args=args)
            return
        # A Redis Cluster: each stream in its own slot. Append to each in turn (the dead-letter stream
        # with the session record it shares a slot with), then ack + delete, as a normal reply does: a
        # failing append stops before the ack, and a worker dying in between leaves the entry pending
        # (redone; the caller drops a second reply by bundle id).
        for add in adds:
            rec = self.session_key
            if rec is None or key_slot(rec.encode()) != key_slot(add[0].encode()):
                rec = None
            self._add_then_ack(keys=[add[0], rec or add[0], add[0]],
                               args=[GROUP, "", DEAD_LETTERS_KEPT_S if rec else 0] + entry_args(add))
        p = self.r.pipeline(transaction=False)
        p.xack(d.stream, GROUP, d.entry_id)
        p.xdel(d.stream, d.entry_id)
        p.execute()

    def _commit(self, d: Delivery, reply: Reply) -> None:
        # The reply first, then ack + delete in one round trip, only once the reply is written. Not
        # the Lua script of _ack_with: copying a bundle through Lua cost Redis 0.45 ms against 0.05 ms
        # for a plain XADD. A worker dying between the two leaves the entry pending: it is redone and
        # the caller drops the second reply (by bundle id), as for any redone bundle.
        backoff = Backoff()
        written = reply is None
        for _ in range(8):
            if self._stop.is_set() and _ > 0:
                return
            try:
                if not written:
                    # NOMKSTREAM: a reply stream deleted with its caller (or session) is not recreated.
                    self.r.xadd(reply[0], {b"b": reply[1]}, maxlen=REPLY_MAXLEN, approximate=True,
                                nomkstream=True)
                    written = True
                p = self.r.pipeline(transaction=False)
                p.xack(d.stream, GROUP, d.entry_id)
                p.xdel(d.stream, d.entry_id)
                p.execute()
                return
            except ConnectionErrors:
                backoff.sleep(self._stop)
            except redis.ResponseError as exc:
                log.warning("worker %s: cannot commit %s: %s", self.name, d.entry_id, exc)
                return
        # Still pending: after idle_ms another worker redoes it; a duplicate reply is dropped by id.

    def _failed(self, d: Delivery, reason: str) -> None:
        log.warning("worker %s: %s %s failed (delivery %d): %s", self.name, d.stream, d.entry_id,
                    d.delivered, reason)
        if d.delivered >= self.max_deliveries:
            self._dead_letter(d, f"failed {d.delivered} times; last: {reason}")
            return
        with suppress(*RedisErrors):  # make it reclaimable now rather than after idle_ms
            self.r.xclaim(d.stream, GROUP, self.consumer, 0, [d.entry_id], idle=self.idle_ms * 10, justid=True)

    def _dead_letter(self, d: Delivery, reason: str) -> None:
        log.warning("worker %s: dead-letter %s %s: %s", self.name, d.stream, d.entry_id, reason)
        entry = dead_letter(d.stream, d.entry_id, reason, d.delivered, self.consumer, d.fields.get(b"b", b""))
        reply = None
        if self.on_dead is not None:
            try:
                reply = self.on_dead(d, reason)
            except Exception:
                reply = None
        adds = [(self.dead_stream, 1000, False, entry)]
        if reply is not None:
            adds.append((reply[0], REPLY_MAXLEN, True, {b"b": reply[1]}))
        try:
            self._ack_with(d, adds)
        except RedisErrors as exc:
            log.warning("worker %s: cannot dead-letter %s: %s", self.name, d.entry_id, exc)

    # -- maintenance: keep own entries fresh, reclaim the dead's ----------------------------

    def _maintain_loop(self) -> None:
        period = max(0.05, self.idle_ms / 1000 / 4)
        last_keep = 0.0
        seen = -1
        while not self._stop.wait(min(period, 0.25)):
            try:
                now = time.monotonic()
                # Idle (nothing taken, nothing done since the last look): the backlog is refreshed and
                # the dead reclaimed every `period` only, not four times a second.
                idle = self._inflight == 0 and self.done == seen
                seen = self.done
                if idle and now - last_keep < period:
                    continue
                streams = self.streams()
                if streams:
                    self.backlog = int(self.r.xlen(streams[0]))
                if now - last_keep >= period:
                    last_keep = now
                    self._keepalive()
                    self._reclaim()
            except RedisErrors + (OSError,):
                continue

    def _keepalive(self) -> None:
        with self._lock:
            working = {s: list(ids) for s, ids in self._working.items() if ids}
        for stream, ids in working.items():
            self.r.xclaim(stream, GROUP, self.consumer, 0, ids, justid=True)

    def _reclaim(self) -> None:
        for stream in self.reclaim_streams():
            with self._lock:
                free = self.capacity - self._inflight
            if free <= 0 or self._stop.is_set():
                return
            try:
                _, claimed, _ = xautoclaim(self.r, stream, GROUP, self.consumer, self.idle_ms, count=free)
            except redis.ResponseError:
                continue
            for eid, fields in claimed:
                info = self.r.xpending_range(stream, GROUP, min=eid, max=eid, count=1)
                if not info:
                    continue  # its owner, slow but alive, completed it meanwhile
                delivered = int(info[0]["times_delivered"])
                d = Delivery(stream, eid, fields or {}, delivered)
                if delivered > self.max_deliveries:
                    self._dead_letter(d, f"delivered {delivered - 1} times without completing (worker crashed?)")
                else:
                    log.info("worker %s: reclaimed %s %s (delivery %d)", self.name, stream, eid, delivered)
                    self._submit(d)
