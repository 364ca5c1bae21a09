# A local lightnet cluster: Redis, the coordinator's HTTP API on port 8000, and one renderer,
# lightop and mux worker each (docs/deploy.md). Works with docker-compose 1.29 and `docker compose` v2.
#
#   bash deploy/build-images.sh                  # the images (export the REDIS_IMAGE it prints)
#   echo "REDIS_PASSWORD=$(head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n')" > .env
#   docker-compose up -d
#   docker-compose up -d --scale lightop=4       # more lightop workers; new jobs use them
#
# Environment (shell or .env): REDIS_PASSWORD (required; URL-safe characters: it goes into the
# Redis URL), LIGHTNET_API_TOKEN (optional: then the API needs `Authorization: Bearer <token>`),
# LIGHTNET_MAX_RUNNING (jobs the coordinator drives at once, default 2), LIGHTNET_PORT (host port, default 8000), LIGHTNET_BIND (host address, default 127.0.0.1), REDIS_IMAGE, LIGHTNET_TAG, REDIS_MAXMEMORY.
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
    LIGHTNET_REDIS: "redis://:${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}@redis:6379/0"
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
    command: ["redis-server", "--dir", "/data", "--appendonly", "yes", "--appendfsync", "everysec",
              "--requirepass", "${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}",
              "--maxmemory", "${REDIS_MAXMEMORY:-2gb}", "--maxmemory-policy", "noeviction"]
    environment:
      REDISCLI_AUTH: "${REDIS_PASSWORD:?set REDIS_PASSWORD (see docker-compose.yml)}"
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD-SHELL", "redis-cli ping | grep -q PONG"]
      interval: 2s
      timeout: 3s
      retries: 15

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
