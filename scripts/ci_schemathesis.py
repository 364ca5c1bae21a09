"""Schemathesis against the live OpenAPI schema of a real coordinator, with an API token: the library's
LocalCluster (redis-server, one lightop worker) and the API tests' coordinator process. Fails on any
5xx, any response outside the schema (status code, content type, headers, body), or a request that
raised inside the app. Usage: python scripts/ci_schemathesis.py [max examples per operation, default 40]
(SCHEMATHESIS_SEED: the seed, default 1); scripts/ci-schemathesis.sh installs schemathesis first."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test helpers, as pytest has them
from helpers.coordinator import Coordinator  # noqa: E402
from lightnet.errors import LightnetError  # noqa: E402
from lightnet.cluster.local import LocalCluster  # noqa: E402

CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,"
          "response_schema_conformance")
# Small limits: whatever jobs the fuzzer manages to queue finish in moments.
LIMITS = {"max_width": 32, "max_height": 32, "max_spp": 2, "max_queued_jobs": 500, "max_upload_bytes": 1_000_000}


def run(examples: int) -> int:
    token = f"schemathesis-{int(time.time())}-{os.getpid()}"
    cluster = LocalCluster(workers=1)
    os.environ["LIGHTNET_CACHE"] = str(cluster.dir / "cache")  # the worker's, the coordinator's too
    env = {"LIGHTNET_API_TOKEN": token, "LIGHTNET_LIMITS": json.dumps(LIMITS),
           "LIGHTNET_CLUSTER_OPTIONS": json.dumps({"no_worker_timeout": 2, "ready_timeout": 10})}
    try:
        with cluster, Coordinator(cluster.url, cluster.dir, env=env) as coord:
            # In the cluster's folder: schemathesis keeps a cache folder (.schemathesis) in its cwd.
            rc = subprocess.run(
                [sys.executable, "-m", "schemathesis.cli", "run", f"{coord.url}/openapi.json", "--checks", CHECKS,
                 "-H", f"Authorization: Bearer {token}", "--phases", "examples,coverage,fuzzing,stateful",
                 "--max-examples", str(examples), "--request-timeout", "30", "--generation-database", "none",
                 "--seed", os.environ.get("SCHEMATHESIS_SEED", "1"), "--no-color",
                 "--exclude-path", "/v1/jobs/{job_id}/events",
                 "--report", "junit", "--report-dir", str(cluster.dir / "report")], cwd=cluster.dir).returncode
            # The event stream is checked by hand: schemathesis cannot read a stream that stays open.
            try:
                code = httpx.get(f"{coord.url}/v1/jobs/nope/events", headers={"Authorization": f"Bearer {token}"},
                                 timeout=5).status_code
            except httpx.HTTPError as exc:
                code = f"no answer ({exc})"
    except (TimeoutError, RuntimeError, LightnetError) as exc:  # a process that never got ready: its log is quoted
        print(f"the cluster did not start: {exc}")
        return 1
    if code != 404:
        print(f"events of an unknown job: HTTP {code}, expected 404")
        rc = 1
    # A request that raised inside the app (uvicorn logs it, whatever status went out) fails the run.
    log = coord.log.read_text(errors="replace")
    if "Exception in ASGI application" in log:
        print("a request raised in the coordinator:\n"
              + "\n".join(log[log.index("Exception in ASGI application"):].splitlines()[:80]))
        rc = 1
    print(f"schemathesis: exit {rc} (logs and report in {cluster.dir})")
    return rc


if __name__ == "__main__":
    sys.exit(run(int(sys.argv[1]) if len(sys.argv) > 1 else 40))
