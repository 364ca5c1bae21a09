{{- /* metrics.serviceMonitor.enabled: a prometheus-operator ServiceMonitor scraping the coordinator's
     /metrics (open without the API token) through its Service. Every coordinator reports the whole
     cluster (read from Redis), so KEDA's queries take `max by` (autoscaling.yaml). */}}
{{- $m := .Values.metrics.serviceMonitor }}
{{- if $m.enabled }}
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: {{ include "lightnet.fullname" . }}-coordinator
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: coordinator
    {{- with $m.labels }}
    {{- toYaml . | nindent 4 }}
    {{- end }}
spec:
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" . "component" "coordinator") | nindent 6 }}
  namespaceSelector:
    matchNames: [{{ .Release.Namespace | quote }}]
  endpoints:
    - port: http
      path: /metrics
      scheme: http
      interval: {{ $m.interval }}
      scrapeTimeout: {{ $m.scrapeTimeout }}
{{- end }}
