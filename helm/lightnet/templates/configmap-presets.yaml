apiVersion: v1
kind: ConfigMap
metadata:
  name: {{ include "lightnet.fullname" . }}-presets
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
data:
  {{- range $path, $_ := .Files.Glob "presets/*.yaml" }}
  {{ base $path }}: |-
    {{- $.Files.Get $path | nindent 4 }}
  {{- end }}
  {{- range $name, $manifest := .Values.presets.extra }}
  {{ $name }}.yaml: |-
    {{- toYaml $manifest | nindent 4 }}
  {{- end }}
