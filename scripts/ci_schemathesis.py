"""Schemathesis against the live OpenAPI schema of a real coordinator: the library's LocalCluster
(a redis-server and one lightop worker on free ports) and the API tests' ``lightnet serve
coordinator`` process, with an API token. Fails on any 5xx, on any response that breaks the schema
(status code, content type, headers, body), and on any request that raised inside the app.

Usage: python scripts/ci_schemathesis.py [max examples per operation, default 40]
(scripts/ci-schemathesis.sh installs schemathesis first; SCHEMATHESIS_SEED picks the seed, default 1).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from api.apihelpers import Coordinator  # noqa: E402
from lightnet.services.local import LocalCluster  # noqa: E402

CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,"
          "response_schema_conformance")
# Small limits: whatever jobs the fuzzer manages to queue finish in moments.
LIMITS = {"max_width": 32, "max_height": 32, "max_spp": 2, "max_queued_jobs": 500, "max_upload_bytes": 1_000_000}
CLUSTER_OPTIONS = {"no_worker_timeout": 2, "ready_timeout": 10}


def run(examples: int) -> int:
    token = f"schemathesis-{int(time.time())}-{os.getpid()}"
    cluster = LocalCluster(workers=1)
    os.environ["LIGHTNET_CACHE"] = str(cluster.dir / "cache")  # the worker's, the coordinator's too
    with cluster:
        coord = Coordinator(cluster.url, cluster.dir, env={
            "LIGHTNET_API_TOKEN": token, "LIGHTNET_LIMITS": json.dumps(LIMITS),
            "LIGHTNET_CLUSTER_OPTIONS": json.dumps(CLUSTER_OPTIONS)})
        try:
            try:
                coord.wait_ready()
            except (TimeoutError, RuntimeError) as exc:   # exited, or never ready: the message quotes its log
                print(f"coordinator did not start: {exc}")
                return 1
            # Run inside the cluster's folder: schemathesis keeps a cache folder (.schemathesis) in its cwd.
            rc = subprocess.run(
                [sys.executable, "-m", "schemathesis.cli", "run", f"{coord.url}/openapi.json", "--checks", CHECKS,
                 "-H", f"Authorization: Bearer {token}", "--phases", "examples,coverage,fuzzing,stateful",
                 "--max-examples", str(examples), "--request-timeout", "30", "--generation-database", "none",
                 "--seed", os.environ.get("SCHEMATHESIS_SEED", "1"), "--no-color",
                 "--exclude-path", "/v1/jobs/{job_id}/events",
                 "--report", "junit", "--report-dir", str(cluster.dir / "report")], cwd=cluster.dir).returncode
            # The event stream is checked by hand: schemathesis cannot read a stream that stays open.
            try:
                with coord.client(token) as http:
                    code = http.get("/v1/jobs/nope/events", timeout=5).status_code
            except httpx.HTTPError:
                code = 0
            if code != 404:
                print(f"events of an unknown job: HTTP {code}, expected 404")
                rc = 1
        finally:
            coord.stop()
        # A request that raised inside the app (uvicorn logs it, whatever status went out) fails the run.
        log = coord.log.read_text(errors="replace")
        if "Exception in ASGI application" in log:
            at = log.index("Exception in ASGI application")
            print("a request raised in the coordinator:\n" + "\n".join(log[at:].splitlines()[:80]))
            rc = 1
    print(f"schemathesis: exit {rc} (logs and report in {cluster.dir})")
    return rc


if __name__ == "__main__":
    sys.exit(run(int(sys.argv[1]) if len(sys.argv) > 1 else 40))
