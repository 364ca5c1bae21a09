# lightnet-coordinator: the HTTP API (`lightnet serve coordinator`, docs/http-api.md) on the base
# image (the Dockerfile at the root). Images go to LIGHTNET_DATA_DIR=/data: mount a volume there.
# Healthy while GET /readyz answers 200 (the API is up and reaches Redis).
ARG LIGHTNET_IMAGE=lightnet:0.1.0
FROM ${LIGHTNET_IMAGE}
EXPOSE 8000
HEALTHCHECK --interval=5s --timeout=5s --start-period=15s --retries=3 \
  CMD ["python", "/opt/lightnet/bin/healthcheck.py", "coordinator"]
CMD ["lightnet", "serve", "coordinator", "--host", "0.0.0.0", "--port", "8000", "--log-level", "INFO"]
