{{- if and .Values.redis.enabled .Values.redis.cluster.enabled }}
{{- /* A Redis Cluster in place of the one Redis (values.yaml redis.cluster; docs/deploy.md, "Past one
     Redis"): masters x (1 + replicasPerMaster) nodes in one StatefulSet, each announcing its stable
     DNS name (so a restarted pod with a new IP is still found), and a Job that joins them once. */}}
{{- $name := include "lightnet.redisClusterName" . }}
{{- $n := int (include "lightnet.redisClusterNodes" .) }}
apiVersion: v1
kind: Service
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: redis-cluster
spec:
  clusterIP: None
  # the nodes find each other (and the Job them) by name from their start
  publishNotReadyAddresses: true
  selector:
    {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis-cluster") | nindent 4 }}
  ports:
    - name: redis
      port: 6379
      targetPort: redis
    - name: bus
      port: 16379
      targetPort: bus
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: {{ $name }}
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: redis-cluster
spec:
  serviceName: {{ $name }}
  replicas: {{ $n }}
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis-cluster") | nindent 6 }}
  template:
    metadata:
      labels:
        {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis-cluster") | nindent 8 }}
    spec:
      {{- include "lightnet.podIdentity" . | nindent 6 }}
      securityContext:
        {{- include "lightnet.redisPodSecurityContext" . | nindent 8 }}
      {{- include "lightnet.scheduling" . | nindent 6 }}
      containers:
        - name: redis
          image: {{ .Values.redis.image }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          # The one Redis's options (redis.yaml), in cluster mode: the nodes file on the volume, the
          # password (on stdin) also for replicas syncing from their master, the pod's DNS name announced.
          {{- $args := printf "--dir /data --appendonly %s --appendfsync everysec --maxmemory %s --maxmemory-policy noeviction --cluster-enabled yes --cluster-config-file /data/nodes.conf --cluster-announce-hostname \"$POD_NAME.%s\" --cluster-preferred-endpoint-type hostname" (ternary "yes" "no" .Values.redis.appendonly) .Values.redis.maxmemory $name }}
          command:
            - sh
            - -c
            - |
              {{- include "lightnet.redisStart" (dict "args" $args "cluster" true) | nindent 14 }}
          env:
            - name: POD_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: REDISCLI_AUTH
              valueFrom:
                secretKeyRef:
                  name: {{ include "lightnet.secretName" . }}
                  key: redis-password
          ports:
            - name: redis
              containerPort: 6379
            - name: bus
              containerPort: 16379
          # ready once it answers, not once joined: `helm install --wait` waits for readiness before
          # the post-install Job that joins the nodes runs (services retry until the cluster is ok)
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
---
apiVersion: batch/v1
kind: Job
metadata:
  name: {{ $name }}-create
  labels:
    {{- include "lightnet.labels" . | nindent 4 }}
    app.kubernetes.io/component: redis-cluster
  annotations:
    # after the StatefulSet exists; an upgrade finds the nodes joined and does nothing
    helm.sh/hook: post-install,post-upgrade
    helm.sh/hook-delete-policy: before-hook-creation,hook-succeeded
spec:
  backoffLimit: 20
  template:
    metadata:
      labels:
        {{- include "lightnet.selectorLabels" (dict "root" . "component" "redis-cluster-create") | nindent 8 }}
    spec:
      restartPolicy: OnFailure
      {{- include "lightnet.podIdentity" . | nindent 6 }}
      securityContext:
        {{- include "lightnet.redisPodSecurityContext" . | nindent 8 }}
      {{- include "lightnet.scheduling" . | nindent 6 }}
      containers:
        - name: create
          image: {{ .Values.redis.image }}
          imagePullPolicy: {{ .Values.image.pullPolicy }}
          # Waits for every node, then assigns the slots once (a cluster already ok is left as it is).
          command:
            - sh
            - -c
            - >-
              for h in {{ range $i := until $n }}{{ printf "%s-%d.%s " $name $i $name }}{{ end }}; do
              until redis-cli -h "$h" ping | grep -q PONG; do sleep 2; done; done;
              redis-cli -h {{ $name }}-0.{{ $name }} cluster info | grep -q cluster_state:ok ||
              redis-cli --cluster create {{ range $i := until $n }}{{ printf "%s-%d.%s:6379 " $name $i $name }}{{ end }}--cluster-replicas {{ .Values.redis.cluster.replicasPerMaster }} --cluster-yes
          env:
            - name: REDISCLI_AUTH
              valueFrom:
                secretKeyRef:
                  name: {{ include "lightnet.secretName" . }}
                  key: redis-password
          resources:
            requests: {cpu: 50m, memory: 32Mi}
            limits: {memory: 64Mi}
          securityContext:
            {{- toYaml .Values.securityContext | nindent 12 }}
{{- end }}
