# A local lightnet cluster: Redis, the coordinator's HTTP API on port 8000, and one renderer,
# lightop and mux worker each (docs/deploy.md). Works with docker-compose 1.29 and `docker compose` v2.
#
#   bash deploy/build-images.sh                  # the images (export the REDIS_IMAGE it prints)
#   echo "REDIS_PASSWORD=$(head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n')" > .env
#   docker-compose up -d
#   docker-compose up -d --scale lightop=4       # more lightop workers; new jobs use them
#
# Environment (shell or .env): REDIS_PASSWORD (required; it reaches redis-server on its standard
# input and the services as LIGHTNET_REDIS_PASSWORD: never a command line or the URL),
# LIGHTNET_API_TOKEN (optional: then the API needs `Authorization: Bearer <token>`),
# LIGHTNET_MAX_RUNNING (jobs the coordinator drives at once, default 2), LIGHTNET_PORT (host port, default 8000), LIGHTNET_BIND (host address, default 127.0.0.1), REDIS_IMAGE, LIGHTNET_TAG, REDIS_MAXMEMORY.
#
# A Redis Cluster instead of one Redis (docs/deploy.md, "Past one Redis"): the profile redis-cluster
# runs three cluster nodes (masters, no replicas) and a one-shot job that joins them; point the
# services at them with the scheme and seed nodes:
#
#   LIGHTNET_REDIS_SCHEME=redis+cluster LIGHTNET_REDIS_HOSTS=redis-c1:6379,redis-c2:6379,redis-c3:6379 \
#     docker-compose --profile redis-cluster up -d
#
# (the single `redis` service still starts, since the services wait for its health check, and holds nothing).
#
# Each lightnet service runs its image's CMD and HEALTHCHECK (services/<role>/Dockerfile): compose
# does not repeat them. Command, environment and health check are the ones the Helm chart runs
# (tests/deploy/test_chart_compose_parity.py checks it).

x-lightnet: &lightnet
  restart: unless-stopped
  depends_on:
    redis:
      condition: service_healthy
  environment: &lightnet-env
    LIGHTNET_REDIS: "${LIGHTNET_REDIS_SCHEME:-redis}://${LIGHTNET_REDIS_HOSTS:-redis:6379}/0"
    LIGHTNET_REDIS_PASSWORD: "${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}"
    LIGHTNET_PRESETS: /etc/lightnet/presets
  # The checkout's presets (networks/), searched before the image's: edit one, no rebuild.
  volumes: &lightnet-volumes
    - ./networks:/etc/lightnet/presets:ro

services:
  redis:
    image: "${REDIS_IMAGE:-redis:7-bookworm}"
    restart: unless-stopped
    # The redis image's own CMD has none of these options and it has no HEALTHCHECK: both stay here.
    # Append-only file on: jobs, their finished tiles and the work streams outlive a Redis restart.
    # noeviction: a full Redis refuses writes (services retry) rather than drop a stream.
    # The password goes in on redis-server's standard input (`redis-server -`), not on its command
    # line where `ps` shows it: the chart's script (helm/lightnet/templates/_helpers.tpl
    # "lightnet.redisStart"; $$ is compose's escape for a $ the shell sees). The image's entrypoint
    # drops root only for a command that starts with redis-server: `user` does it for the shell.
    user: redis
    command:
      - sh
      - -c
      - |
        umask 0077
        pw=$$(printf '%s' "$$REDISCLI_AUTH" | sed 's/[\\"]/\\&/g')
        exec redis-server - --dir /data --appendonly yes --appendfsync everysec --maxmemory ${REDIS_MAXMEMORY:-2gb} --maxmemory-policy noeviction <<EOF
        requirepass "$$pw"
        EOF
    environment:
      REDISCLI_AUTH: "${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}"
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD-SHELL", "redis-cli ping | grep -q PONG"]
      interval: 2s
      timeout: 3s
      retries: 15

  # The redis-cluster profile: three Redis Cluster nodes (each a master; the cluster bus on port
  # 16379) and the job that assigns them the slots once (it does nothing when they already form a
  # cluster). Same password, persistence and memory policy as `redis`.
  redis-c1: &redis-cluster-node
    image: "${REDIS_IMAGE:-redis:7-bookworm}"
    profiles: [redis-cluster]
    restart: unless-stopped
    user: redis
    command:
      - sh
      - -c
      - |
        umask 0077
        pw=$$(printf '%s' "$$REDISCLI_AUTH" | sed 's/[\\"]/\\&/g')
        exec redis-server - --dir /data --appendonly yes --appendfsync everysec --maxmemory ${REDIS_MAXMEMORY:-2gb} --maxmemory-policy noeviction --cluster-enabled yes --cluster-config-file /data/nodes.conf <<EOF
        requirepass "$$pw"
        masterauth "$$pw"
        EOF
    environment:
      REDISCLI_AUTH: "${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}"
    volumes:
      - redis-c1-data:/data
    healthcheck:
      test: ["CMD-SHELL", "redis-cli ping | grep -q PONG"]
      interval: 2s
      timeout: 3s
      retries: 15

  redis-c2:
    <<: *redis-cluster-node
    volumes:
      - redis-c2-data:/data

  redis-c3:
    <<: *redis-cluster-node
    volumes:
      - redis-c3-data:/data

  redis-cluster-init:
    image: "${REDIS_IMAGE:-redis:7-bookworm}"
    profiles: [redis-cluster]
    restart: "no"
    depends_on:
      redis-c1: {condition: service_healthy}
      redis-c2: {condition: service_healthy}
      redis-c3: {condition: service_healthy}
    environment:
      REDISCLI_AUTH: "${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}"
    command: ["sh", "-c", "redis-cli -h redis-c1 cluster info | grep -q cluster_state:ok ||
               redis-cli --cluster create redis-c1:6379 redis-c2:6379 redis-c3:6379 --cluster-yes"]

  coordinator:
    <<: *lightnet
    image: "lightnet-coordinator:${LIGHTNET_TAG:-0.1.0}"
    environment:
      <<: *lightnet-env
      LIGHTNET_DATA_DIR: /data
      LIGHTNET_API_TOKEN: "${LIGHTNET_API_TOKEN:-}"
      LIGHTNET_MAX_RUNNING: "${LIGHTNET_MAX_RUNNING:-2}"
    ports:
      - "${LIGHTNET_BIND:-127.0.0.1}:${LIGHTNET_PORT:-8000}:8000"
    volumes:
      - ./networks:/etc/lightnet/presets:ro
      - coordinator-data:/data

  renderer:
    <<: *lightnet
    image: "lightnet-renderer:${LIGHTNET_TAG:-0.1.0}"

  lightop:
    <<: *lightnet
    image: "lightnet-lightop:${LIGHTNET_TAG:-0.1.0}"

  mux:
    <<: *lightnet
    image: "lightnet-mux:${LIGHTNET_TAG:-0.1.0}"

volumes:
  redis-data:
  coordinator-data:
  redis-c1-data:
  redis-c2-data:
  redis-c3-data:
