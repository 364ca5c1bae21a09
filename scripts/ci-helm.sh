#!/usr/bin/env bash
# Chart checks, offline: builds helm into the tool cache if it is missing (about 4 minutes, once),
# `helm lint` and `helm template` with default values and with KEDA on, then the chart tests:
# every rendered manifest against the Kubernetes schemas (kubernetes-validate, strict), the
# ScaledObjects against KEDA's CRD schema, the chart/compose parity test and the hardening test
# (ServiceAccount, security contexts, ServiceMonitor against its CRD schema, helm test, the Redis
# password on no command line).
# Usage: bash scripts/ci-helm.sh
set -euo pipefail
cd "$(dirname "$0")/.."

HELM_VERSION=v4.3.2
BIN=${XDG_CACHE_HOME:-$HOME/.cache}/lightnet-tools/bin
export LIGHTNET_HELM=$BIN/helm
now() { date +%s.%N; }
took() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1fs", b - a }'; }

t=$(now)
if ! [ -x "$LIGHTNET_HELM" ] || ! "$LIGHTNET_HELM" version 2>/dev/null | grep -q "${HELM_VERSION%.*}"; then
  export PATH=$PATH:/usr/local/go/bin
  if ! command -v go >/dev/null 2>&1; then
    echo "[ci-helm] error: helm is not in $BIN and there is no Go toolchain (>= 1.24) to build it" >&2; exit 1
  fi
  mkdir -p "$BIN"
  echo "[ci-helm] building helm $HELM_VERSION into $BIN ..."
  GOBIN=$BIN go install "helm.sh/helm/v4/cmd/helm@$HELM_VERSION"
fi
echo "[ci-helm] helm: $("$LIGHTNET_HELM" version --short 2>/dev/null || "$LIGHTNET_HELM" version) ($(took "$t"))"
[ -x .venv/bin/python ] || bash scripts/setup.sh --no-render
.venv/bin/python -c 'import kubernetes_validate, jsonschema' 2>/dev/null \
  || .venv/bin/python -m pip install -q 'kubernetes-validate>=1.30' 'jsonschema>=4.0'

t=$(now)
for sets in "" "--set autoscaling.keda.enabled=true" "--set metrics.serviceMonitor.enabled=true"; do
  # shellcheck disable=SC2086
  "$LIGHTNET_HELM" lint --strict helm/lightnet $sets 2>&1 | grep -v "symbolic link"
  # shellcheck disable=SC2086
  "$LIGHTNET_HELM" template ci helm/lightnet $sets 2>/dev/null | grep -c '^kind:' \
    | xargs -I{} echo "[ci-helm] helm template ${sets:-(default values)}: {} objects"
done
echo "[ci-helm] lint and template: $(took "$t")"

t=$(now)
.venv/bin/python -m pytest -q -p no:cacheprovider tests/deploy/test_helm_chart.py tests/deploy/test_chart_compose_parity.py \
  tests/deploy/test_chart_hardening.py
echo "[ci-helm] chart tests: $(took "$t")"
