"""Writes that belong to a live session: made only while the session's record exists.

A session's keys are deleted when it ends; a worker still finishing a setup task, a report or a dead
letter must not bring one back, since nothing would ever delete it again. Checking first and writing
after would race with the end, so the check and the write are one Lua script (atomic in Redis).
"""

from __future__ import annotations

import redis

from ..errors import SessionEnded  # noqa: F401 - SessionEnded lives in errors.py, importable here as before

# KEYS[1] = the session record, KEYS[2] = the key written; ARGV = command, then its arguments.
# Answers 0 when the session ended, else {the command's answer} (a nil answer, SET NX on a taken
# key, arrives as [None]).
_IF_LIVE = """
if redis.call('exists', KEYS[1]) == 0 then return 0 end
return {redis.call(ARGV[1], KEYS[2], unpack(ARGV, 2))}
"""


def live_call(r: redis.Redis, record: str, command: str, key: str, *args):
    """Run ``command key *args`` if the session whose record is ``record`` still exists, else raise
    SessionEnded (nothing is written)."""
    out = r.register_script(_IF_LIVE)(keys=[record, key], args=[command, *args])
    if not isinstance(out, list):
        raise SessionEnded(f"session ended (its record {record} is gone); {command} {key} not written")
    return out[0] if out else None
