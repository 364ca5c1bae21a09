#!/usr/bin/env bash
# Builds the local stand-in for python:3.11-slim where no container registry is reachable:
# a Debian bookworm minbase (debootstrap, from the same mirror apt uses) with python3, python3-venv
# and ca-certificates, plus this machine's CA bundle so pip inside reaches PyPI, `docker import`ed
# as $LIGHTNET_LOCAL_BASE (default lightnet-local/python:3.11-bookworm); and on it the stand-in for
# the redis:7 image, Debian's redis-server ($LIGHTNET_LOCAL_REDIS, default
# lightnet-local/redis:7-bookworm), since the compose file's Redis cannot be pulled either.
# Idempotent: does nothing when the images exist (--force rebuilds them). Needs root and dockerd.
# Usage: bash deploy/build-local-base.sh [--force]
set -euo pipefail

IMAGE=${LIGHTNET_LOCAL_BASE:-lightnet-local/python:3.11-bookworm}
REDIS_IMAGE=${LIGHTNET_LOCAL_REDIS:-lightnet-local/redis:7-bookworm}
SUITE=bookworm
HOST_CA=${HOST_CA_BUNDLE:-/etc/ssl/certs/ca-certificates.crt}
FORCE=${1:-}

have() { [ "$FORCE" != "--force" ] && docker image inspect "$1" >/dev/null 2>&1; }

# Redis as the official image runs it: as user redis, data in /data, `redis-server` as the command.
build_redis() {
  if have "$REDIS_IMAGE"; then echo "build-local-base: $REDIS_IMAGE exists"; return; fi
  docker build -q -t "$REDIS_IMAGE" - >/dev/null <<DOCKERFILE
FROM $IMAGE
RUN apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      redis-server redis-tools >/dev/null && rm -rf /var/lib/apt/lists/* \
 && mkdir -p /data && chown redis:redis /data
USER redis
WORKDIR /data
EXPOSE 6379
CMD ["redis-server", "--dir", "/data", "--protected-mode", "no"]
DOCKERFILE
  echo "build-local-base: built $REDIS_IMAGE"
}

if have "$IMAGE"; then
  echo "build-local-base: $IMAGE exists"; build_redis; exit 0
fi
command -v debootstrap >/dev/null || {
  apt-get update -qq; DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null; }

# The mirror apt uses here (deb822 .sources or one-line .list), else Debian's default.
mirror() {
  local f
  for f in /etc/apt/sources.list.d/*.sources /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -f "$f" ] || continue
    awk -v suite="$SUITE" '
      /^URIs:/ { uri = $2 }
      /^Suites:/ { for (i = 2; i <= NF; i++) if ($i == suite) { print uri; exit } }
      /^deb / && $3 == suite { print $2; exit }' "$f"
  done | grep -v -- '-security' | head -n1
}
MIRROR=${DEBIAN_MIRROR:-$(mirror)}
MIRROR=${MIRROR:-http://deb.debian.org/debian}

ROOT=$(mktemp -d /tmp/lightnet-rootfs.XXXXXX)
trap 'rm -rf "$ROOT"' EXIT
echo "build-local-base: debootstrap $SUITE from $MIRROR"
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates "$SUITE" "$ROOT" "$MIRROR" \
  > "$ROOT.log" 2>&1 || { tail -n 30 "$ROOT.log"; exit 1; }
rm -f "$ROOT.log"
# The host's bundle: it holds whatever CA this network's TLS to PyPI is signed by.
cp "$HOST_CA" "$ROOT/etc/ssl/certs/ca-certificates.crt"
# What python:3.11-slim has that the image builds rely on: `python` on PATH, no apt caches.
ln -sf python3 "$ROOT/usr/bin/python"
rm -rf "$ROOT"/var/cache/apt/archives/*.deb "$ROOT"/var/lib/apt/lists/* "$ROOT"/tmp/*

tar -C "$ROOT" -c . | docker import \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'ENV LANG=C.UTF-8' \
  --change 'ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt' \
  --change 'ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt' \
  --change 'CMD ["python3"]' \
  - "$IMAGE" >/dev/null
echo "build-local-base: built $IMAGE ($(docker image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1/1e6}'))"
build_redis
