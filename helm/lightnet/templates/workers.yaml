{{- /* renderer, lightop and mux: `lightnet serve <role>`, alike but for their resources. */}}
{{- range $role := list "renderer" "lightop" "mux" }}
{{- $w := index $.Values $role }}
{{- $name := printf "%s-%s" (include "lightnet.fullname" $) $role }}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" $ | nindent 4 }}
    app.kubernetes.io/component: {{ $role }}
spec:
  {{- if not $.Values.autoscaling.enabled }}
  replicas: {{ $w.replicas }}
  {{- end }}
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" $ "component" $role) | nindent 6 }}
  template:
    metadata:
      labels:
        {{- include "lightnet.selectorLabels" (dict "root" $ "component" $role) | nindent 8 }}
      annotations:
        {{- include "lightnet.checksums" $ | nindent 8 }}
    spec:
      {{- include "lightnet.podIdentity" $ | nindent 6 }}
      securityContext:
        {{- toYaml $.Values.podSecurityContext | nindent 8 }}
      # A worker leaves its sessions on SIGTERM; its unanswered bundles are redone by the others.
      terminationGracePeriodSeconds: 30
      {{- include "lightnet.scheduling" $ | nindent 6 }}
      initContainers:
        {{- include "lightnet.kernelCacheInit" (dict "root" $ "component" $role) | nindent 8 }}
      containers:
        - name: {{ $role }}
          image: {{ include "lightnet.image" (dict "root" $ "component" $role) }}
          imagePullPolicy: {{ $.Values.image.pullPolicy }}
          command: ["lightnet", "serve", {{ $role | quote }}, "--log-level", "INFO"]
          env:
            {{- include "lightnet.env" $ | nindent 12 }}
          # Ready: this pod's worker is announced in Redis. Alive: the same, or Redis itself is
          # down (workers ride out a Redis outage; restarting them would not help).
          readinessProbe:
            exec:
              command: ["python", "/opt/lightnet/bin/healthcheck.py", {{ $role | quote }}]
            initialDelaySeconds: 3
            periodSeconds: 10
            timeoutSeconds: 5
          livenessProbe:
            exec:
              command: ["python", "/opt/lightnet/bin/healthcheck.py", {{ $role | quote }}, "--redis-down-ok"]
            initialDelaySeconds: 15
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            {{- toYaml $w.resources | nindent 12 }}
          securityContext:
            {{- toYaml $.Values.securityContext | nindent 12 }}
          volumeMounts:
            {{- include "lightnet.presetMount" $ | nindent 12 }}
            {{- include "lightnet.scratchMounts" $ | nindent 12 }}
      volumes:
        {{- include "lightnet.presetVolume" $ | nindent 8 }}
        {{- include "lightnet.scratchVolumes" $ | nindent 8 }}
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" $ | nindent 4 }}
    app.kubernetes.io/component: {{ $role }}
spec:
  maxUnavailable: {{ $w.pdb.maxUnavailable }}
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" $ "component" $role) | nindent 6 }}
{{- end }}
