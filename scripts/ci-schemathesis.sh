#!/usr/bin/env bash
# Schemathesis against the live OpenAPI schema of a real coordinator (scripts/ci_schemathesis.py
# starts the cluster with lightnet.cluster.local and says what it checks).
# Usage: bash scripts/ci-schemathesis.sh [max examples per operation, default 40]
set -euo pipefail
cd "$(dirname "$0")/.."
PY="$PWD/.venv/bin/python"
if ! $PY -c "import schemathesis" 2>/dev/null; then
  $PY -m pip install -q "schemathesis>=4.0"
fi
exec $PY scripts/ci_schemathesis.py "$@"
