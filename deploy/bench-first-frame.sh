#!/usr/bin/env bash
# A fresh container's first frame with the numba cache baked into the image (warm) against the
# same container with an empty cache (cold: NUMBA_CACHE_DIR pointed at an empty folder), for a few
# presets on the Cornell box. Prints the wall time of `docker run` and the renderer's own line.
# Usage: bash deploy/bench-first-frame.sh [IMAGE] [SIZE] [SPP]
set -euo pipefail
IMAGE=${1:-lightnet:0.1.0}
SIZE=${2:-64}
SPP=${3:-4}
now() { date +%s.%N; }
printf '%-10s %-5s %8s  %s\n' preset cache "run (s)" "render summary"
for net in direct pathtrace gi; do
  for cache in warm cold; do
    env=(); [ "$cache" = cold ] && env=(-e NUMBA_CACHE_DIR=/tmp/empty-cache)
    t=$(now)
    line=$(docker run --rm "${env[@]}" "$IMAGE" sh -c "
      python -c 'import yaml; d = yaml.safe_load(open(\"/opt/lightnet/examples/cornell-box/scene.yaml\"));
d[\"camera\"][\"width\"] = d[\"camera\"][\"height\"] = $SIZE; yaml.safe_dump(d, open(\"/tmp/s.yaml\", \"w\"))' &&
      lightnet render /tmp/s.yaml --network $net --spp $SPP -q -o /tmp/o.exr" 2>&1 | tail -n1)
    printf '%-10s %-5s %8.1f  %s\n' "$net" "$cache" "$(awk -v a="$t" -v b="$(now)" 'BEGIN{print b-a}')" \
      "$(sed 's/^.*: \([0-9]*x\)/\1/' <<<"$line")"
  done
done
