#!/usr/bin/env bash
# Sets up lightnet in ./.venv (Python >= 3.11) and renders the example Cornell box, embedded.
# Usage: bash scripts/setup.sh            (set up and render)
#        bash scripts/setup.sh --no-render (set up only)
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
apt_install() {
  # Installs Debian packages only when a command is missing; `apt-get update` once per run.
  if [ -z "${APT_UPDATED:-}" ]; then as_root apt-get update -qq; APT_UPDATED=1; fi
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "$@" >/dev/null
}

PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "lightnet needs Python >= 3.11 (found: $("$PY" --version 2>&1))" >&2; exit 1
fi
if [ ! -x .venv/bin/python ]; then
  if ! "$PY" -m venv .venv 2>/dev/null; then
    rm -rf .venv
    apt_install python3-venv
    "$PY" -m venv .venv
  fi
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test]'
# Every preset's kernels compiled now (about a minute, once; the cache is stamped with the kernel
# sources' content, so it stays valid until they change): the first render of any network is warm.
.venv/bin/python deploy/warm_numba_cache.py examples --beside-code >/dev/null

if [ "${1:-}" != "--no-render" ]; then
  mkdir -p out
  .venv/bin/lightnet render examples/cornell-box/scene.yaml --network pathtrace --spp 16 \
    -o out/cornell-box.exr --png --aovs
  echo "wrote out/cornell-box.exr and out/cornell-box.png"
fi
