#!/usr/bin/env bash
# Runs the whole test suite; installs what the tests need (the venv, redis-server) first.
# Extra arguments go to pytest. Skips are listed (-rs); a skip whose reason does not start with
# "optional:" (an optional tool) fails the run (tests/conftest.py, docs/testing.md).
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
if ! command -v redis-server >/dev/null 2>&1; then
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq redis-server >/dev/null
fi
# Tests start their own redis-server on free ports; a system service is not needed.
bash scripts/setup.sh --no-render
exec .venv/bin/python -m pytest -q -rs -p no:cacheprovider "$@"
