{{- /* The ServiceAccount every pod of the release runs as (_helpers.tpl "lightnet.podIdentity"). No
     Role is bound to it and its token is not mounted, here or in the pods: lightnet never calls the
     Kubernetes API. */}}
{{- if .Values.serviceAccount.create }}
apiVersion: v1
kind: ServiceAccount
metadata:
  name: {{ include "lightnet.serviceAccountName" . }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
  {{- with .Values.serviceAccount.annotations }}
  annotations:
    {{- toYaml . | nindent 4 }}
  {{- end }}
automountServiceAccountToken: false
{{- end }}
