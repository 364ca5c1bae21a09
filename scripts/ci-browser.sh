#!/usr/bin/env bash
# Installs the headless browser the web viewer's test drives (tests/api/test_web_viewer.py):
# Debian's chromium and chromium-driver. selenium comes with the venv (pyproject's test extra).
# Run before scripts/test.sh; under CI the viewer test fails (not skips) without the browser.
set -euo pipefail
cd "$(dirname "$0")/.."

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
  as_root apt-get update -qq
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq chromium chromium-driver >/dev/null
fi
chromium --version 2>/dev/null | head -1
chromedriver --version | head -1
