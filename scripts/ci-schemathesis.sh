#!/usr/bin/env bash
# Schemathesis against the live OpenAPI schema of a real coordinator: a redis-server, one lightop
# worker and `lightnet serve coordinator` on free ports, with an API token. Fails on any 5xx and on
# any response that breaks the schema (status code, content type, headers, body).
# Usage: bash scripts/ci-schemathesis.sh [max examples per operation, default 40]
set -euo pipefail
cd "$(dirname "$0")/.."
PY="$PWD/.venv/bin/python"
EXAMPLES="${1:-40}"
if ! $PY -c "import schemathesis" 2>/dev/null; then
  $PY -m pip install -q "schemathesis>=4.0"
fi
WORK="$(mktemp -d /tmp/lightnet-schemathesis.XXXXXX)"
free_port() { $PY -c "import socket; s=socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])"; }
RPORT="$(free_port)"; APORT="$(free_port)"
TOKEN="schemathesis-$(date +%s)-$$"
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT

redis-server --port "$RPORT" --bind 127.0.0.1 --save "" --appendonly no --dir "$WORK" >"$WORK/redis.log" 2>&1 &
PIDS+=($!)
URL="redis://127.0.0.1:$RPORT/0"
for _ in $(seq 100); do redis-cli -p "$RPORT" ping >/dev/null 2>&1 && break; sleep 0.1; done

export LIGHTNET_CACHE="$WORK/cache"
$PY -m lightnet.cli serve lightop --redis "$URL" >"$WORK/lightop.log" 2>&1 &
PIDS+=($!)
# Small limits: whatever jobs the fuzzer manages to queue finish in moments.
LIGHTNET_API_TOKEN="$TOKEN" \
LIGHTNET_LIMITS='{"max_width": 32, "max_height": 32, "max_spp": 2, "max_queued_jobs": 500, "max_upload_bytes": 1000000}' \
LIGHTNET_CLUSTER_OPTIONS='{"no_worker_timeout": 2, "ready_timeout": 10}' \
  $PY -m lightnet.cli serve coordinator --port "$APORT" --redis "$URL" --data-dir "$WORK/data" \
      >"$WORK/coordinator.log" 2>&1 &
PIDS+=($!)
# HTTP status of a GET (curl may not be installed): status URL [bearer token]
status() { $PY -c "import sys, httpx
h = {'Authorization': 'Bearer ' + sys.argv[2]} if len(sys.argv) > 2 else {}
try: print(httpx.get(sys.argv[1], headers=h, timeout=5).status_code)
except httpx.HTTPError: print(0)" "$@"; }
for _ in $(seq 300); do [ "$(status "http://127.0.0.1:$APORT/readyz")" = 200 ] && break; sleep 0.1; done
[ "$(status "http://127.0.0.1:$APORT/readyz")" = 200 ] || { echo "coordinator did not start:"; tail -50 "$WORK/coordinator.log"; exit 1; }

set +e
# Run inside $WORK: schemathesis keeps a cache folder (.schemathesis) in its working directory.
(cd "$WORK" && $PY -m schemathesis.cli run "http://127.0.0.1:$APORT/openapi.json" \
  --checks not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,response_schema_conformance \
  -H "Authorization: Bearer $TOKEN" \
  --phases examples,coverage,fuzzing,stateful \
  --max-examples "$EXAMPLES" --request-timeout 30 --generation-database none --seed "${SCHEMATHESIS_SEED:-1}" --no-color \
  --exclude-path /v1/jobs/{job_id}/events \
  --report junit --report-dir "$WORK/report")
rc=$?
set -e
# The event stream is checked by hand: schemathesis cannot read a stream that stays open.
code=$(status "http://127.0.0.1:$APORT/v1/jobs/nope/events" "$TOKEN")
[ "$code" = 404 ] || { echo "events of an unknown job: HTTP $code, expected 404"; rc=1; }
# A request that raised inside the app (uvicorn logs it, whatever status went out) fails the run.
if grep -q "Exception in ASGI application" "$WORK/coordinator.log"; then
  echo "a request raised in the coordinator:"; grep -A40 "Exception in ASGI application" "$WORK/coordinator.log" | head -80; rc=1
fi
echo "schemathesis: exit $rc (logs and report in $WORK)"
exit $rc
