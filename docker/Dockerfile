# The DFSPH lab on a GPU host: `docker compose -f docker/compose.yaml up` (see README.md).
# Build context is the repository root: docker build -f docker/Dockerfile .
# Warp ships its own CUDA runtime; the host's NVIDIA driver is mounted by the NVIDIA container toolkit,
# so a plain Python base image is enough (no CUDA base image).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,utility \
    VENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH \
    WARP_CACHE_PATH=/home/dfsph/.cache/warp

WORKDIR /app
COPY . /app

# The same install as the Makefile's $(STAMP) recipe (a venv, pip upgraded, the project installed
# editable from the source tree) with the ray extra (compose's profile "ray"), without the test and bench extras. tests/test_docker.py checks it.
RUN python -m venv $VENV \
 && $VENV/bin/pip install -q --upgrade pip \
 && $VENV/bin/pip install -q -e '.[ray]'

RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin dfsph \
 && mkdir -p /data /home/dfsph/.cache/warp \
 && chown -R dfsph:dfsph /data /home/dfsph/.cache \
 && install -m 0755 /app/docker/entrypoint.sh /usr/local/bin/dfsph-entrypoint

USER dfsph
VOLUME ["/data"]
# 8000: REST API and dashboard; 8080: viser 3D viewer
EXPOSE 8000 8080

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
  CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4)"]

# Picks --device cuda or cpu (with a log line when no GPU is visible), then execs the command.
ENTRYPOINT ["dfsph-entrypoint"]
# Binding 0.0.0.0 makes the server require a token: it reads DFSPH_TOKEN from the environment.
CMD ["dfsph", "serve", "--host", "0.0.0.0", "--port", "8000", "--data", "/data", "--viewer-host", "0.0.0.0"]
