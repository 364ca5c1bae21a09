"""Jobs in tests: waiting for one to reach a state over HTTP, and draining the job queue in Redis so
an earlier test's jobs are not in a later one's way. The states are the library's
(``lightnet.jobs.store``), never listed again here."""

from __future__ import annotations

import time

import httpx

from lightnet.distribution.keys import JOBS_QUEUE, JOBS_RUNNING
from lightnet.jobs.store import TERMINAL, JobStore

__all__ = ["TERMINAL", "drain", "wait_job"]


def wait_job(client: httpx.Client, job_id: str, timeout: float = 300, states=TERMINAL) -> dict:
    """The job's record (``GET /v1/jobs/ID``) once its state is one of ``states`` (by default: it
    ended); a TimeoutError naming the state it is still in after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        j = client.get(f"/v1/jobs/{job_id}").json()
        if j["state"] in states:
            return j
        if time.monotonic() >= deadline:
            raise TimeoutError(f"job {job_id} still {j['state']} after {timeout}s (waiting for {'/'.join(states)})")
        time.sleep(0.1)


def drain(store: JobStore) -> None:
    """Cancel every queued or running job an earlier test left: none is left for a later ``claim`` or
    ``recover`` to find (a cancelled job holds no lease and is in neither set)."""
    for jid in [*store.r.zrange(JOBS_QUEUE, 0, -1), *store.r.smembers(JOBS_RUNNING)]:
        store.cancel(jid.decode())
    assert not store.r.zcard(JOBS_QUEUE) and not store.r.scard(JOBS_RUNNING)
