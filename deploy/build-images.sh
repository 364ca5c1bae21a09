#!/usr/bin/env bash
# Builds every lightnet image: the base (Dockerfile at the root), then one thin image per role
# (services/<role>/Dockerfile). Idempotent: docker's layer cache makes a rebuild of unchanged
# sources a no-op. Uses python:3.11-slim when it can be pulled; where no registry is reachable it
# builds the local stand-ins first (deploy/build-local-base.sh) and uses those.
# Prints REDIS_IMAGE=... last: the Redis image docker-compose.yml should run (export it).
# Usage: bash deploy/build-images.sh      env: BASE_IMAGE, REDIS_IMAGE, LIGHTNET_TAG (default 0.1.0)
set -euo pipefail
cd "$(dirname "$0")/.."

TAG=${LIGHTNET_TAG:-0.1.0}
ROLES=(coordinator renderer lightop mux)
LOCAL_BASE=${LIGHTNET_LOCAL_BASE:-lightnet-local/python:3.11-bookworm}
LOCAL_REDIS=${LIGHTNET_LOCAL_REDIS:-lightnet-local/redis:7-bookworm}

now() { date +%s.%N; }
took() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1fs", b - a }'; }
pullable() { docker image inspect "$1" >/dev/null 2>&1 || timeout 300 docker pull -q "$1" >/dev/null 2>&1; }

if [ -z "${BASE_IMAGE:-}" ] || [ -z "${REDIS_IMAGE:-}" ]; then
  if pullable python:3.11-slim && pullable redis:7-bookworm; then
    BASE_IMAGE=${BASE_IMAGE:-python:3.11-slim}; REDIS_IMAGE=${REDIS_IMAGE:-redis:7-bookworm}
  else
    echo "build-images: no registry reachable; using local stand-ins $LOCAL_BASE, $LOCAL_REDIS"
    t=$(now); bash deploy/build-local-base.sh; echo "build-images: local base images: $(took "$t")"
    BASE_IMAGE=${BASE_IMAGE:-$LOCAL_BASE}; REDIS_IMAGE=${REDIS_IMAGE:-$LOCAL_REDIS}
  fi
fi

build() {  # build TAG DOCKERFILE ARGS...: quiet, but the log is shown when it fails
  local tag=$1 file=$2 log; shift 2
  log=$(mktemp)
  if ! docker build "$@" -t "$tag" -f "$file" . >"$log" 2>&1; then
    tail -n 40 "$log"; rm -f "$log"; echo "build-images: building $tag failed" >&2; exit 1
  fi
  rm -f "$log"
}

t=$(now)
build "lightnet:$TAG" Dockerfile --build-arg BASE_IMAGE="$BASE_IMAGE"
echo "build-images: lightnet:$TAG (on $BASE_IMAGE): $(took "$t")"
for role in "${ROLES[@]}"; do
  t=$(now)
  build "lightnet-$role:$TAG" "services/$role/Dockerfile" --build-arg LIGHTNET_IMAGE="lightnet:$TAG"
  echo "build-images: lightnet-$role:$TAG: $(took "$t")"
done
# Earlier builds of these images, now untagged: only ours (the base's label), only untagged ones.
docker image prune -f --filter label=io.lightnet.image >/dev/null || true
echo "REDIS_IMAGE=$REDIS_IMAGE"
