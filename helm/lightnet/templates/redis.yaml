{{- if and .Values.redis.enabled (not .Values.redis.cluster.enabled) }}
{{- $host := include "lightnet.redisHost" . }}
apiVersion: v1
kind: Service
metadata:
  name: {{ $host }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: redis
spec:
  clusterIP: None
  selector:
    {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis") | nindent 4 }}
  ports:
    - name: redis
      port: 6379
      targetPort: redis
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: {{ $host }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: redis
spec:
  serviceName: {{ $host }}
  replicas: 1
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis") | nindent 6 }}
  template:
    metadata:
      labels:
        {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis") | nindent 8 }}
    spec:
      {{- include "lightnet.podIdentity" . | nindent 6 }}
      securityContext:
        {{- include "lightnet.redisPodSecurityContext" . | nindent 8 }}
      {{- include "lightnet.scheduling" . | nindent 6 }}
      containers:
        - name: redis
          image: {{ .Values.redis.image }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          # As docker-compose.yml runs it: append-only file, password (on stdin, not the command
          # line: _helpers.tpl "lightnet.redisStart"), noeviction (a full Redis refuses writes,
          # which the services retry, rather than drop a stream).
          {{- $args := printf "--dir /data --appendonly %s --appendfsync everysec --maxmemory %s --maxmemory-policy noeviction" (ternary "yes" "no" .Values.redis.appendonly) .Values.redis.maxmemory }}
          command:
            - sh
            - -c
            - |
              {{- include "lightnet.redisStart" (dict "args" $args "cluster" false) | nindent 14 }}
          env:
            - name: REDISCLI_AUTH
              valueFrom:
                secretKeyRef:
                  name: {{ include "lightnet.secretName" . }}
                  key: redis-password
          ports:
            - name: redis
              containerPort: 6379
          readinessProbe:
            exec:
              command: ["sh", "-c", "redis-cli ping | grep -q PONG"]
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:
            exec:
              command: ["sh", "-c", "redis-cli ping | grep -q -e PONG -e LOADING"]
            initialDelaySeconds: 20
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 6
          resources:
            {{- toYaml .Values.redis.resources | nindent 12 }}
          securityContext:
            {{- toYaml .Values.securityContext | nindent 12 }}
          volumeMounts:
            - name: data
              mountPath: /data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        {{- with .Values.redis.persistence.storageClass }}
        storageClassName: {{ . }}
        {{- end }}
        resources:
          requests:
            storage: {{ .Values.redis.persistence.size }}
{{- end }}
