# lightnet-lightop: `lightnet serve lightop` on the base image (the Dockerfile at the root).
# Healthy while this container's worker is announced in Redis (deploy/healthcheck.py).
ARG LIGHTNET_IMAGE=lightnet:0.1.0
FROM ${LIGHTNET_IMAGE}
HEALTHCHECK --interval=5s --timeout=5s --start-period=10s --retries=3 \
  CMD ["python", "/opt/lightnet/bin/healthcheck.py", "lightop"]
CMD ["lightnet", "serve", "lightop", "--log-level", "INFO"]
