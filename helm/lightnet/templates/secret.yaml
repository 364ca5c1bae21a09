{{- if not .Values.auth.existingSecret }}
{{- $name := include "lightnet.secretName" . }}
{{- $old := (lookup "v1" "Secret" .Release.Namespace $name).data | default dict }}
{{- $token := .Values.auth.apiToken | default (get $old "api-token" | default "" | b64dec) | default (randAlphaNum 32) }}
{{- $pw := .Values.redis.password | default (get $old "redis-password" | default "" | b64dec) | default (randAlphaNum 32) }}
apiVersion: v1
kind: Secret
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
type: Opaque
data:
  api-token: {{ $token | b64enc | quote }}
  {{- if .Values.redis.enabled }}
  {{- /* The URL carries no password: the services read it from LIGHTNET_REDIS_PASSWORD (this key). */}}
  redis-password: {{ $pw | b64enc | quote }}
  {{- if .Values.redis.cluster.enabled }}
  redis-url: {{ printf "redis+cluster://%s/0" (include "lightnet.redisClusterSeeds" .) | b64enc | quote }}
  {{- else }}
  redis-url: {{ printf "redis://%s:6379/0" (include "lightnet.redisHost" .) | b64enc | quote }}
  {{- end }}
  {{- else }}
  redis-url: {{ required "redis.external.url is required when redis.enabled is false" .Values.redis.external.url | b64enc | quote }}
  {{- end }}
{{- end }}
