#!/usr/bin/env bash
# The compose cluster, exercised for real: installs docker.io and docker-compose if missing, starts
# dockerd if none runs, builds the base and role images (deploy/build-images.sh), brings up
# docker-compose.yml, runs tests/deploy/compose_driver.py against it over HTTP (a job's EXR against
# the embedded render, --scale lightop=4, docker kill of a lightop mid-job, docker restart of the
# coordinator mid-job) and takes it down with `docker-compose down -v`. Prints each phase's time.
# Target: under 20 minutes (a first build on a new machine: debootstrap ~2.5 min + base ~1.5 min).
# Usage: bash scripts/ci-compose.sh   (LIGHTNET_COMPOSE_ARGS="--coordinator-stop kill": docker kill + start
# instead of docker restart for the coordinator phase)
set -euo pipefail
cd "$(dirname "$0")/.."

T0=$(date +%s.%N)
now() { date +%s.%N; }
phase_start() { PHASE=$1; PT=$(now); echo "[ci-compose] $PHASE ..."; }
phase_end() { echo "[ci-compose] $PHASE: $(awk -v a="$PT" -v b="$(now)" 'BEGIN { printf "%.1fs", b - a }')"; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

phase_start "install docker.io, docker-compose"
missing=()
command -v dockerd >/dev/null 2>&1 || missing+=(docker.io)
command -v docker-compose >/dev/null 2>&1 || missing+=(docker-compose)
command -v debootstrap >/dev/null 2>&1 || missing+=(debootstrap)
if [ ${#missing[@]} -gt 0 ]; then
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "${missing[@]}" >/dev/null
fi
[ -x .venv/bin/python ] || bash scripts/setup.sh --no-render
phase_end

phase_start "start dockerd"
DOCKERD_PID=
if ! docker info >/dev/null 2>&1; then
  log=${TMPDIR:-/tmp}/lightnet-ci-dockerd.log
  as_root dockerd >"$log" 2>&1 &
  DOCKERD_PID=$!
  for _ in $(seq 1 60); do docker info >/dev/null 2>&1 && break; sleep 1; done
  docker info >/dev/null 2>&1 || { echo "[ci-compose] dockerd did not start:"; tail -n 30 "$log"; exit 1; }
fi
phase_end

PROJECT=lightnet-ci-$$
export REDIS_PASSWORD=$(head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n')
export LIGHTNET_API_TOKEN=$(head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n')
export LIGHTNET_PORT=$(.venv/bin/python -c 'from lightnet.cluster.local import free_port; print(free_port())')
cleanup() {
  rc=$?
  if [ $rc -ne 0 ]; then
    echo "[ci-compose] failed; last logs:"; docker-compose -p "$PROJECT" logs --tail 30 2>&1 | tail -n 120 || true
  fi
  phase_start "docker-compose down -v"
  docker-compose -p "$PROJECT" down -v --remove-orphans >/dev/null 2>&1 || true
  phase_end
  [ -n "$DOCKERD_PID" ] && kill "$DOCKERD_PID" 2>/dev/null || true
  echo "[ci-compose] total: $(awk -v a="$T0" -v b="$(now)" 'BEGIN { printf "%.1fs", b - a }')"
  exit $rc
}
trap cleanup EXIT

phase_start "build images"
out=$(bash deploy/build-images.sh)
echo "$out"
export REDIS_IMAGE=$(sed -n 's/^REDIS_IMAGE=//p' <<<"$out")
phase_end

phase_start "docker-compose up -d"
docker-compose -p "$PROJECT" up -d --scale lightop=2 2>&1 | tail -n 3
phase_end

phase_start "jobs over HTTP (compose_driver.py)"
PYTHONPATH=tests .venv/bin/python tests/deploy/compose_driver.py --project "$PROJECT" --port "$LIGHTNET_PORT" \
  --token "$LIGHTNET_API_TOKEN" --scale 4 ${LIGHTNET_COMPOSE_ARGS:-}
phase_end
