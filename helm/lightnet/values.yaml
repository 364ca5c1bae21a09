# Values of the lightnet chart. Every key is checked by values.schema.json.
# Sizing figures (what a pod needs for a given photon count, scene, bundle size): docs/deploy.md.

image:
  # Images are <registry>/<prefix>-<role>:<tag>, one per role: lightnet-coordinator,
  # lightnet-renderer, lightnet-lightop, lightnet-mux (built by deploy/build-images.sh).
  registry: ""
  prefix: lightnet
  tag: "0.1.0"
  pullPolicy: IfNotPresent
imagePullSecrets: []

# The API token (LIGHTNET_API_TOKEN) and the Redis password live in one Secret.
# Empty values are generated at install and kept on upgrade.
auth:
  apiToken: ""
  # An existing Secret to use instead (keys: api-token, redis-url, and redis-password when the
  # chart runs Redis: the services read it as LIGHTNET_REDIS_PASSWORD, so redis-url need not hold
  # it). The chart then creates no Secret.
  existingSecret: ""

redis:
  # true: Redis runs as a StatefulSet with a PersistentVolumeClaim (append-only file on).
  # false: every service uses external.url (put the password in the URL: redis://:PW@host:6379/0,
  # or a Redis Cluster's redis+cluster://:PW@host:6379,host:6379,...; it reaches the services
  # from the Secret as an environment variable, never on a command line).
  enabled: true
  image: redis:7-bookworm
  password: ""
  # Redis holds the work streams (bundles in flight: about window x bundle size per replica and
  # caller), finished tiles of running jobs and the scenes (docs/deploy.md, "What to size").
  maxmemory: 2gb
  appendonly: true
  persistence:
    size: 8Gi
    storageClass: ""
  resources:
    requests: {cpu: 250m, memory: 512Mi}
    limits: {memory: 3Gi}
  # A Redis Cluster in place of the one Redis, past what one Redis core moves (docs/deploy.md,
  # "Past one Redis"). With enabled (and redis.enabled): a StatefulSet of
  # masters x (1 + replicasPerMaster) cluster nodes, each with the options, password, persistence
  # and resources above, and a Job that joins them once (redis-cli --cluster create); every
  # service gets a redis+cluster:// URL naming the nodes. An external cluster instead: redis.enabled
  # false and external.url redis+cluster://:PW@node1:6379,node2:6379,... (rediss+cluster:// for TLS).
  cluster:
    enabled: false
    masters: 3
    replicasPerMaster: 1
  external:
    url: ""

# Preset manifests: the ones the package ships, plus `extra` (name: manifest), mounted from a
# ConfigMap at /etc/lightnet/presets in every lightnet pod (LIGHTNET_PRESETS); an extra preset
# with a shipped name overrides it.
presets:
  extra: {}

coordinator:
  replicas: 1
  # Jobs one coordinator drives at once (LIGHTNET_MAX_RUNNING).
  concurrency: 2
  resources:
    requests: {cpu: 500m, memory: 1Gi}
    limits: {memory: 4Gi}
  # Finished images (LIGHTNET_DATA_DIR). More than one coordinator needs ReadWriteMany.
  persistence:
    enabled: true
    size: 20Gi
    storageClass: ""
    accessMode: ReadWriteOnce
  service:
    type: ClusterIP
    port: 8000
  ingress:
    enabled: false
    className: ""
    host: lightnet.example.com
    annotations: {}
    # e.g. [{secretName: lightnet-tls, hosts: [lightnet.example.com]}]
    tls: []
  pdb:
    maxUnavailable: 1

# The workers. replicas is the fixed count when autoscaling is off (or the start count).
renderer:
  replicas: 1
  resources:
    requests: {cpu: "1", memory: 1Gi}
    limits: {memory: 4Gi}
  pdb:
    maxUnavailable: 1
  autoscaling:
    minReplicas: 1
    maxReplicas: 4

lightop:
  replicas: 2
  # A lightop worker holds the photon maps and irradiance caches of the sessions it serves: size
  # its memory by photon count and scene (docs/deploy.md).
  resources:
    requests: {cpu: "1", memory: 2Gi}
    limits: {memory: 8Gi}
  pdb:
    maxUnavailable: 1
  autoscaling:
    minReplicas: 2
    maxReplicas: 16

mux:
  replicas: 1
  resources:
    requests: {cpu: 250m, memory: 512Mi}
    limits: {memory: 2Gi}
  pdb:
    maxUnavailable: 1
  autoscaling:
    minReplicas: 1
    maxReplicas: 4

autoscaling:
  # Worker autoscaling: off, an HPA on CPU per worker Deployment, or KEDA (keda.enabled).
  enabled: true
  targetCPUUtilizationPercentage: 70
  keda:
    # A ScaledObject per worker Deployment instead of an HPA (needs KEDA and a Prometheus that
    # scrapes the coordinator's /metrics). Its triggers read the lag (bundles not yet delivered)
    # and the pending entries (delivered, not yet answered) of the nodes' work streams: lag alone
    # reads zero while bundles are in flight, so pending keeps busy workers from being scaled in.
    enabled: false
    prometheusAddress: http://prometheus-server.monitoring.svc:9090
    pollingInterval: 10
    cooldownPeriod: 120
    # Target per worker: lag and pending entries per lightop/mux replica, active jobs per renderer.
    lagPerReplica: 4
    pendingPerReplica: 3
    # Work per lightop/mux replica in CPU seconds: bundles waiting x each node's measured CPU seconds
    # per bundle (lightnet_node_pending_cpu_seconds; docs/deploy.md, "Scaling"). Not required: a
    # chart values file without it renders no such trigger.
    cpuSecondsPerReplica: 2
    jobsPerRenderer: 1

# The ServiceAccount every pod of the release runs as (its API token is never mounted: lightnet
# does not talk to the Kubernetes API). create false: name an existing one (empty: "default").
serviceAccount:
  create: true
  name: ""
  annotations: {}

metrics:
  # A prometheus-operator ServiceMonitor for the coordinator's /metrics (needs the operator's CRDs).
  # Off: Prometheus finds the coordinator pods by their prometheus.io/* annotations instead.
  serviceMonitor:
    enabled: false
    interval: 30s
    scrapeTimeout: 10s
    # extra labels, e.g. the `release: prometheus` a kube-prometheus-stack selects ServiceMonitors by
    labels: {}

podSecurityContext:
  runAsNonRoot: true
  runAsUser: 10001
  runAsGroup: 10001
  fsGroup: 10001
  seccompProfile:            # the container runtime's default syscall filter (restricted Pod Security)
    type: RuntimeDefault
securityContext:
  allowPrivilegeEscalation: false
  capabilities:
    drop: [ALL]
  # Writable only where a container must write: lightnet's /tmp and kernel cache (emptyDirs),
  # the coordinator's data volume, Redis's /data.
  readOnlyRootFilesystem: true

nodeSelector: {}
tolerations: []
affinity: {}
