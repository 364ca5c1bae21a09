{{- /* Per worker Deployment: a KEDA ScaledObject (autoscaling.keda.enabled) or an HPA on CPU.
     KEDA's triggers read the coordinator's /metrics through Prometheus: lightnet's work streams
     are per session (ln:{session}:n:{node}:r{i}), so there is no fixed stream name for KEDA's
     redis-streams scaler to watch; the coordinator reports them for every live session. Every
     coordinator reports the whole cluster (read from Redis): `max by` counts each series once. */}}
{{- if .Values.autoscaling.enabled }}
{{- $k := .Values.autoscaling.keda }}
{{- range $role := list "renderer" "lightop" "mux" }}
{{- $w := index $.Values $role }}
{{- $name := printf "%s-%s" (include "lightnet.fullname" $) $role }}
{{- $job := printf "%s-coordinator" (include "lightnet.fullname" $) }}
---
{{- if $k.enabled }}
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" $ | nindent 4 }}
    app.kubernetes.io/component: {{ $role }}
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: {{ $name }}
  minReplicaCount: {{ $w.autoscaling.minReplicas }}
  maxReplicaCount: {{ $w.autoscaling.maxReplicas }}
  pollingInterval: {{ $k.pollingInterval }}
  cooldownPeriod: {{ $k.cooldownPeriod }}
  triggers:
    {{- if eq $role "renderer" }}
    # Renderers: one per job in setup or rendering (queued ones count too: they start next).
    - type: prometheus
      name: active-jobs
      metadata:
        serverAddress: {{ $k.prometheusAddress | quote }}
        query: sum(max by (state) (lightnet_jobs{state=~"queued|setup|rendering"})) or vector(0)
        threshold: {{ $k.jobsPerRenderer | quote }}
    {{- else }}
    # Lag: bundles in the nodes' streams not yet delivered to a worker.
    - type: prometheus
      name: stream-lag
      metadata:
        serverAddress: {{ $k.prometheusAddress | quote }}
        query: (sum(max by (node) (lightnet_node_stream_length)) - sum(max by (node) (lightnet_node_pending))) or vector(0)
        threshold: {{ $k.lagPerReplica | quote }}
    # Pending: delivered, not yet answered (in flight). Lag reads zero while workers hold every
    # bundle, so without this trigger busy workers would be scaled in mid-frame.
    - type: prometheus
      name: stream-pending
      metadata:
        serverAddress: {{ $k.prometheusAddress | quote }}
        query: sum(max by (node) (lightnet_node_pending)) or vector(0)
        threshold: {{ $k.pendingPerReplica | quote }}
    {{- if $k.cpuSecondsPerReplica }}
    # Cost: the work waiting in CPU seconds (bundles not yet answered x each node's measured CPU
    # seconds per bundle), so a queue of costly bundles gets more workers than one of cheap ones.
    - type: prometheus
      name: pending-cpu-seconds
      metadata:
        serverAddress: {{ $k.prometheusAddress | quote }}
        query: sum(max by (node) (lightnet_node_pending_cpu_seconds)) or vector(0)
        threshold: {{ $k.cpuSecondsPerReplica | quote }}
    {{- end }}
    {{- end }}
{{- else }}
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" $ | nindent 4 }}
    app.kubernetes.io/component: {{ $role }}
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: {{ $name }}
  minReplicas: {{ $w.autoscaling.minReplicas }}
  maxReplicas: {{ $w.autoscaling.maxReplicas }}
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: {{ $.Values.autoscaling.targetCPUUtilizationPercentage }}
{{- end }}
{{- end }}
{{- end }}
