{{- /* `helm test RELEASE`: a Pod of the chart's own coordinator image (python, no curl in it; no public
     image is pulled) that asks the coordinator's Service for /healthz (the API answers) and /readyz
     (it reaches Redis), retrying for WAIT_S seconds while the release starts. Exit 0 when both
     answer 200. tests/deploy/test_chart_hardening.py runs this same command against a real
     coordinator. */}}
{{- $svc := printf "%s-coordinator" (include "lightnet.fullname" .) }}
apiVersion: v1
kind: Pod
metadata:
  name: {{ include "lightnet.fullname" . }}-test-coordinator
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: test
  annotations:
    helm.sh/hook: test
    helm.sh/hook-delete-policy: before-hook-creation,hook-succeeded
spec:
  restartPolicy: Never
  {{- include "lightnet.podIdentity" . | nindent 2 }}
  securityContext:
    {{- toYaml .Values.podSecurityContext | nindent 4 }}
  {{- include "lightnet.scheduling" . | nindent 2 }}
  containers:
    - name: check
      image: {{ include "lightnet.image" (dict "root" . "component" "coordinator") }}
      imagePullPolicy: {{ .Values.image.pullPolicy }}
      command:
        - python
        - -c
        - |
          import os, sys, time, urllib.request
          base, deadline = os.environ["COORDINATOR_URL"], time.monotonic() + float(os.environ["WAIT_S"])
          for path in ("/healthz", "/readyz"):
              while True:
                  try:
                      with urllib.request.urlopen(base + path, timeout=5) as r:
                          body = r.read(300).decode(errors="replace")
                          if r.status == 200:
                              print(f"{path}: {r.status} {body}")
                              break
                          err = f"status {r.status}"
                  except Exception as exc:   # refused, timed out, or an HTTP error status (503)
                      err = exc
                  if time.monotonic() > deadline:
                      sys.exit(f"{path}: {err}")
                  time.sleep(2)
      env:
        - name: COORDINATOR_URL
          value: http://{{ $svc }}:{{ .Values.coordinator.service.port }}
        - name: WAIT_S
          value: "60"
      resources:
        requests: {cpu: 50m, memory: 64Mi}
        limits: {memory: 128Mi}
      securityContext:
        {{- toYaml .Values.securityContext | nindent 8 }}
