# The lightnet base image: the library and its CLI in a venv, numba kernels compiled into the image,
# a non-root user. The per-role images (services/<role>/Dockerfile) add only a command and a health
# check. Build: bash deploy/build-images.sh (or: docker build -t lightnet:0.1.0 .).
# Where no registry is reachable, deploy/build-local-base.sh makes a local stand-in for BASE_IMAGE.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
# deploy/build-images.sh prunes untagged images with this label (earlier builds), no others.
LABEL io.lightnet.image="lightnet"

ENV VIRTUAL_ENV=/opt/lightnet/venv \
    PATH=/opt/lightnet/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/lightnet/numba-cache \
    LIGHTNET_DATA_DIR=/data \
    LIGHTNET_EXAMPLES=/opt/lightnet/examples

RUN groupadd --system --gid 10001 lightnet \
 && useradd --system --uid 10001 --gid lightnet --create-home --home-dir /home/lightnet \
      --shell /usr/sbin/nologin lightnet \
 && python3 -m venv "$VIRTUAL_ENV"

# Dependencies first: this layer is rebuilt only when pyproject.toml changes, not with the code.
COPY pyproject.toml deploy/pyproject_deps.py /opt/lightnet/deps/
RUN python3 /opt/lightnet/deps/pyproject_deps.py /opt/lightnet/deps/pyproject.toml > /opt/lightnet/deps/requirements.txt \
 && pip install -r /opt/lightnet/deps/requirements.txt

# The code, installed as a user would (not editable): presets come from the package itself.
COPY pyproject.toml README.md /opt/lightnet/src/
COPY shared /opt/lightnet/src/shared
COPY services/coordinator/lightnet_coordinator /opt/lightnet/src/services/coordinator/lightnet_coordinator
RUN pip install --no-deps /opt/lightnet/src \
 && rm -rf /opt/lightnet/src

COPY examples /opt/lightnet/examples
COPY deploy/warm_numba_cache.py deploy/healthcheck.py /opt/lightnet/bin/
RUN mkdir -p "$NUMBA_CACHE_DIR" "$LIGHTNET_DATA_DIR" \
 && chown lightnet:lightnet "$NUMBA_CACHE_DIR" "$LIGHTNET_DATA_DIR"

USER lightnet
WORKDIR /home/lightnet
# Compile the kernels now (as the runtime user, so it may add to the cache later): a fresh
# container's first frame then loads them instead of compiling for about 10 s.
RUN python /opt/lightnet/bin/warm_numba_cache.py /opt/lightnet/examples

CMD ["lightnet", "--help"]
