{{/* Names, labels and the pieces every lightnet pod shares. */}}

{{- define "lightnet.fullname" -}}
{{- if contains .Chart.Name .Release.Name -}}
{{- .Release.Name | trunc 40 | trimSuffix "-" -}}
{{- else -}}
{{- printf "%s-%s" .Release.Name .Chart.Name | trunc 40 | trimSuffix "-" -}}
{{- end -}}
{{- end -}}

{{- define "lightnet.labels" -}}
app.kubernetes.io/name: {{ .Chart.Name }}
app.kubernetes.io/instance: {{ .Release.Name }}
app.kubernetes.io/version: {{ .Chart.AppVersion | quote }}
app.kubernetes.io/managed-by: {{ .Release.Service }}
helm.sh/chart: {{ printf "%s-%s" .Chart.Name .Chart.Version }}
{{- end -}}

{{/* selectorLabels: dict "root" . "component" "lightop" */}}
{{- define "lightnet.selectorLabels" -}}
app.kubernetes.io/name: {{ .root.Chart.Name }}
app.kubernetes.io/instance: {{ .root.Release.Name }}
app.kubernetes.io/component: {{ .component }}
{{- end -}}

{{- define "lightnet.image" -}}
{{- $v := .root.Values.image -}}
{{- $repo := printf "%s-%s" $v.prefix .component -}}
{{- if $v.registry }}{{ $repo = printf "%s/%s" (trimSuffix "/" $v.registry) $repo }}{{ end -}}
{{- printf "%s:%s" $repo $v.tag -}}
{{- end -}}

{{- define "lightnet.secretName" -}}
{{- default (printf "%s-secrets" (include "lightnet.fullname" .)) .Values.auth.existingSecret -}}
{{- end -}}

{{- define "lightnet.redisHost" -}}
{{- printf "%s-redis" (include "lightnet.fullname" .) -}}
{{- end -}}

{{/* The Redis Cluster's nodes (redis.cluster.enabled): pod names of its StatefulSet and their
     stable DNS names, host:port,host:port,... (the seed nodes of the redis+cluster:// URL). */}}
{{- define "lightnet.redisClusterName" -}}
{{- printf "%s-redis-cluster" (include "lightnet.fullname" .) -}}
{{- end -}}

{{- define "lightnet.redisClusterNodes" -}}
{{- $c := .Values.redis.cluster -}}
{{- int (mul $c.masters (add 1 $c.replicasPerMaster)) -}}
{{- end -}}

{{- define "lightnet.redisClusterSeeds" -}}
{{- $name := include "lightnet.redisClusterName" . -}}
{{- $seeds := list -}}
{{- range $i := until (int (include "lightnet.redisClusterNodes" .)) -}}
{{- $seeds = append $seeds (printf "%s-%d.%s:6379" $name $i $name) -}}
{{- end -}}
{{- join "," $seeds -}}
{{- end -}}

{{/* The environment of every lightnet service: the Redis URL (from the Secret, it carries the
     password) and the preset folder. Keep in step with docker-compose.yml (parity test). */}}
{{- define "lightnet.env" -}}
- name: LIGHTNET_REDIS
  valueFrom:
    secretKeyRef:
      name: {{ include "lightnet.secretName" . }}
      key: redis-url
- name: LIGHTNET_PRESETS
  value: /etc/lightnet/presets
{{- end -}}

{{- define "lightnet.presetVolume" -}}
- name: presets
  configMap:
    name: {{ include "lightnet.fullname" . }}-presets
{{- end -}}

{{- define "lightnet.presetMount" -}}
- name: presets
  mountPath: /etc/lightnet/presets
  readOnly: true
{{- end -}}

{{/* Roll pods when the presets or the Secret change. */}}
{{- define "lightnet.checksums" -}}
checksum/presets: {{ include (print .Template.BasePath "/configmap-presets.yaml") . | sha256sum }}
{{- end -}}

{{- define "lightnet.scheduling" -}}
{{- with .Values.nodeSelector }}
nodeSelector:
  {{- toYaml . | nindent 2 }}
{{- end }}
{{- with .Values.tolerations }}
tolerations:
  {{- toYaml . | nindent 2 }}
{{- end }}
{{- with .Values.affinity }}
affinity:
  {{- toYaml . | nindent 2 }}
{{- end }}
{{- with .Values.imagePullSecrets }}
imagePullSecrets:
  {{- toYaml . | nindent 2 }}
{{- end }}
{{- end -}}
