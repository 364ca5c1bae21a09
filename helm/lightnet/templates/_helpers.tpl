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

{{/* The environment of every lightnet service: the Redis URL and, when the chart runs Redis, its
     password (both from the Secret; the password in a variable of its own, never in the URL or on a
     command line: `ps` shows no environment), and the preset folder. Keep in step with
     docker-compose.yml (parity test). */}}
{{- define "lightnet.env" -}}
- name: LIGHTNET_REDIS
  valueFrom:
    secretKeyRef:
      name: {{ include "lightnet.secretName" . }}
      key: redis-url
{{- if .Values.redis.enabled }}
- name: LIGHTNET_REDIS_PASSWORD
  valueFrom:
    secretKeyRef:
      name: {{ include "lightnet.secretName" . }}
      key: redis-password
{{- end }}
- name: LIGHTNET_PRESETS
  value: /etc/lightnet/presets
{{- end -}}

{{/* Every pod runs as the release's ServiceAccount, without its API token: lightnet never talks
     to the Kubernetes API, so a compromised pod holds no credential for it. */}}
{{- define "lightnet.serviceAccountName" -}}
{{- if .Values.serviceAccount.create -}}
{{- default (include "lightnet.fullname" .) .Values.serviceAccount.name -}}
{{- else -}}
{{- default "default" .Values.serviceAccount.name -}}
{{- end -}}
{{- end -}}

{{- define "lightnet.podIdentity" -}}
serviceAccountName: {{ include "lightnet.serviceAccountName" . }}
automountServiceAccountToken: false
{{- end -}}

{{/* Redis's pods: its image's user (999), the same syscall filter as lightnet's pods. */}}
{{- define "lightnet.redisPodSecurityContext" -}}
runAsNonRoot: true
runAsUser: 999
runAsGroup: 999
fsGroup: 999
seccompProfile:
  type: RuntimeDefault
{{- end -}}

{{/* The Redis password reaches redis-server as configuration on its standard input (`redis-server -`),
     never as --requirepass on its command line, where `ps` (and /proc/PID/cmdline) would show it:
     the shell reads it from REDISCLI_AUTH (from the Secret; redis-cli in the probes uses it too),
     quotes it for Redis's config parser (backslash and double quote escaped) and execs redis-server
     with a here-document (dash passes it through a pipe: nothing is written, the root filesystem
     stays read-only). umask 0077: Redis's files readable by it alone, as the redis image's own
     entrypoint sets for redis-server. "args": the options; "cluster" true adds masterauth (replicas
     syncing). docker-compose.yml runs the same script (parity test). */}}
{{- define "lightnet.redisStart" -}}
umask 0077
pw=$(printf '%s' "$REDISCLI_AUTH" | sed 's/[\\"]/\\&/g')
exec redis-server - {{ .args }} <<EOF
requirepass "$pw"
{{- if .cluster }}
masterauth "$pw"
{{- end }}
EOF
{{- end -}}

{{/* Writable places of a lightnet container whose root filesystem is read-only: /tmp (the scene
     cache, LIGHTNET_CACHE, and Python's temporary files) and the numba kernel cache. numba refuses
     to define a cached kernel without a writable cache folder ("cannot cache function ... no
     locator available"), so the cache is an emptyDir that an init container first fills with the
     kernels compiled into the image (a pod then loads them instead of compiling for 10-20 s). */}}
{{- define "lightnet.scratchVolumes" -}}
- name: tmp
  emptyDir: {}
- name: numba-cache
  emptyDir: {}
{{- end -}}

{{- define "lightnet.scratchMounts" -}}
- name: tmp
  mountPath: /tmp
- name: numba-cache
  mountPath: /opt/lightnet/numba-cache
{{- end -}}

{{/* dict "root" . "component" "lightop": the init container that copies the image's compiled
     kernels into the writable kernel cache. */}}
{{- define "lightnet.kernelCacheInit" -}}
- name: kernel-cache
  image: {{ include "lightnet.image" . }}
  imagePullPolicy: {{ .root.Values.image.pullPolicy }}
  command: ["cp", "-a", "/opt/lightnet/numba-cache/.", "/seed/"]
  resources:
    requests: {cpu: 50m, memory: 32Mi}
    limits: {memory: 128Mi}
  securityContext:
    {{- toYaml .root.Values.securityContext | nindent 4 }}
  volumeMounts:
    - name: numba-cache
      mountPath: /seed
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
