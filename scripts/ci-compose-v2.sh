#!/usr/bin/env bash
# The compose test again with `docker compose` v2 (the CLI plugin) instead of Debian's
# docker-compose 1.29: docker-compose.yml must work with both. Debian bookworm ships no v2, so the
# plugin is built from the Go module proxy once (github.com/docker/compose/v5, about 4 minutes)
# and cached; the test then runs with a `docker-compose` shim that calls `docker compose`.
# Usage: bash scripts/ci-compose-v2.sh
set -euo pipefail
cd "$(dirname "$0")/.."

COMPOSE_VERSION=v5.6.0
BIN=${XDG_CACHE_HOME:-$HOME/.cache}/lightnet-tools/compose-$COMPOSE_VERSION
PLUGIN_DIR=${DOCKER_CONFIG:-$HOME/.docker}/cli-plugins
export PATH=$PATH:/usr/local/go/bin
if ! [ -x "$BIN/docker-compose" ]; then
  command -v go >/dev/null 2>&1 || { echo "[ci-compose-v2] error: no Go toolchain to build docker compose" >&2; exit 1; }
  echo "[ci-compose-v2] building docker compose $COMPOSE_VERSION into $BIN ..."
  work=$(mktemp -d)
  # A temporary module: `go install pkg@version` refuses compose's go.mod (it has exclude directives).
  (cd "$work" && go mod init lightnet-compose-build >/dev/null 2>&1 \
     && go get "github.com/docker/compose/v5/cmd@$COMPOSE_VERSION" \
     && mkdir -p "$BIN" && go build -o "$BIN/docker-compose" github.com/docker/compose/v5/cmd)
  rm -rf "$work"
fi
mkdir -p "$PLUGIN_DIR"
cp "$BIN/docker-compose" "$PLUGIN_DIR/docker-compose"
shim=$(mktemp -d)
trap 'rm -rf "$shim"' EXIT
printf '#!/bin/sh\nexec docker compose "$@"\n' > "$shim/docker-compose"
chmod +x "$shim/docker-compose"
echo "[ci-compose-v2] $(docker compose version 2>/dev/null || echo 'docker compose: dockerd not started yet')"
PATH="$shim:$PATH" bash scripts/ci-compose.sh
