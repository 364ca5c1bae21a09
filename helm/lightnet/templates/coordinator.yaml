{{- $name := printf "%s-coordinator" (include "lightnet.fullname" .) }}
{{- $c := .Values.coordinator }}
{{- if $c.persistence.enabled }}
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: {{ $name }}-data
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: coordinator
spec:
  accessModes: [{{ $c.persistence.accessMode }}]
  {{- with $c.persistence.storageClass }}
  storageClassName: {{ . }}
  {{- end }}
  resources:
    requests:
      storage: {{ $c.persistence.size }}
---
{{- end }}
apiVersion: apps/v1
kind: Deployment
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: coordinator
spec:
  replicas: {{ $c.replicas }}
  {{- if and $c.persistence.enabled (eq $c.persistence.accessMode "ReadWriteOnce") }}
  strategy:
    type: Recreate  # a ReadWriteOnce volume cannot be mounted by the old and the new pod at once
  {{- end }}
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" . "component" "coordinator") | nindent 6 }}
  template:
    metadata:
      labels:
        {{- include "lightnet.selectorLabels" (dict "root" . "component" "coordinator") | nindent 8 }}
      annotations:
        {{- include "lightnet.checksums" . | nindent 8 }}
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      {{- include "lightnet.podIdentity" . | nindent 6 }}
      securityContext:
        {{- toYaml .Values.podSecurityContext | nindent 8 }}
      {{- include "lightnet.scheduling" . | nindent 6 }}
      initContainers:
        {{- include "lightnet.kernelCacheInit" (dict "root" . "component" "coordinator") | nindent 8 }}
      containers:
        - name: coordinator
          image: {{ include "lightnet.image" (dict "root" . "component" "coordinator") }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          command: ["lightnet", "serve", "coordinator", "--host", "0.0.0.0", "--port", "8000", "--log-level", "INFO"]
          env:
            {{- include "lightnet.env" . | nindent 12 }}
            - name: LIGHTNET_DATA_DIR
              value: /data
            - name: LIGHTNET_API_TOKEN
              valueFrom:
                secretKeyRef:
                  name: {{ include "lightnet.secretName" . }}
                  key: api-token
            - name: LIGHTNET_MAX_RUNNING
              value: {{ $c.concurrency | quote }}
          ports:
            - name: http
              containerPort: 8000
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 2
            failureThreshold: 30
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            timeoutSeconds: 5
          resources:
            {{- toYaml $c.resources | nindent 12 }}
          securityContext:
            {{- toYaml .Values.securityContext | nindent 12 }}
          volumeMounts:
            {{- include "lightnet.presetMount" . | nindent 12 }}
            {{- include "lightnet.scratchMounts" . | nindent 12 }}
            - name: data
              mountPath: /data
      volumes:
        {{- include "lightnet.presetVolume" . | nindent 8 }}
        {{- include "lightnet.scratchVolumes" . | nindent 8 }}
        - name: data
          {{- if $c.persistence.enabled }}
          persistentVolumeClaim:
            claimName: {{ $name }}-data
          {{- else }}
          emptyDir: {}
          {{- end }}
---
apiVersion: v1
kind: Service
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: coordinator
spec:
  type: {{ $c.service.type }}
  selector:
    {{- include "lightnet.selectorLabels" (dict "root" . "component" "coordinator") | nindent 4 }}
  ports:
    - name: http
      port: {{ $c.service.port }}
      targetPort: http
---
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: coordinator
spec:
  maxUnavailable: {{ $c.pdb.maxUnavailable }}
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" . "component" "coordinator") | nindent 6 }}
{{- if $c.ingress.enabled }}
---
apiVersion: networking.k8s.io/v1
kind: Ingress
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: coordinator
  {{- with $c.ingress.annotations }}
  annotations:
    {{- toYaml . | nindent 4 }}
  {{- end }}
spec:
  {{- with $c.ingress.className }}
  ingressClassName: {{ . }}
  {{- end }}
  {{- with $c.ingress.tls }}
  tls:
    {{- toYaml . | nindent 4 }}
  {{- end }}
  rules:
    - host: {{ $c.ingress.host | quote }}
      http:
        paths:
          - path: /
            pathType: Prefix
            backend:
              service:
                name: {{ $name }}
                port:
                  name: http
{{- end }}
