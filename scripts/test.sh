#!/usr/bin/env bash
# Runs every check; installs what they need first (redis-server, chromium, the venv, helm, docker).
#   1. the Helm chart checks (scripts/ci-helm.sh: builds helm once, lint, template, chart tests)
#   2. schemathesis against the live HTTP API (scripts/ci-schemathesis.sh)
#   3. the compose cluster for real, with docker-compose 1.29 and `docker compose` v2
#      (scripts/ci-compose.sh, ci-compose-v2.sh; LIGHTNET_SKIP_COMPOSE=1 leaves them out, and says so)
#   4. the pytest suite, last, so its summary closes the output. Extra arguments go to pytest.
# Skips are listed (-rs); a skip whose reason does not start with "optional:" (an optional tool)
# fails the run (tests/conftest.py, docs/testing.md).
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
if ! command -v redis-server >/dev/null 2>&1 || ! command -v openssl >/dev/null 2>&1; then
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq redis-server openssl >/dev/null
fi
# Tests start their own redis-server on free ports; a system service is not needed.
bash scripts/ci-browser.sh
bash scripts/setup.sh --no-render
bash scripts/ci-helm.sh
bash scripts/ci-schemathesis.sh
if [ -n "${LIGHTNET_SKIP_COMPOSE:-}" ]; then
  echo "[test] SKIPPED: the compose cluster test (LIGHTNET_SKIP_COMPOSE is set)"
else
  bash scripts/ci-compose.sh
  bash scripts/ci-compose-v2.sh   # the same test with `docker compose` v2
fi
exec .venv/bin/python -m pytest -q -rs -p no:cacheprovider "$@"
