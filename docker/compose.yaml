# The DFSPH lab on a GPU host (needs Docker with the NVIDIA container toolkit):
#   export DFSPH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
#   docker compose -f docker/compose.yaml up -d --build
# API and dashboard: http://127.0.0.1:8000 (docs at /docs); 3D viewer: http://127.0.0.1:8080.
# Ports are published on the host's loopback only; reach them from another machine through an SSH
# tunnel (ssh -L 8000:127.0.0.1:8000 -L 8080:127.0.0.1:8080 gpu-host), or set DFSPH_BIND=0.0.0.0
# to publish on every interface (the token then guards every mutating route).
# Without a visible GPU the entrypoint logs "no GPU visible: running on the CPU (slow)" and runs on the CPU.
name: dfsph-lab

services:
  lab:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: dfsph-lab:latest
    restart: unless-stopped
    environment:
      DFSPH_TOKEN: ${DFSPH_TOKEN:?set DFSPH_TOKEN to a secret token, see the GPU host section of README.md}
      DFSPH_DEVICE: ${DFSPH_DEVICE:-}
    ports:
      - "${DFSPH_BIND:-127.0.0.1}:8000:8000"
      - "${DFSPH_BIND:-127.0.0.1}:8080:8080"
    volumes:
      - dfsph-data:/data
      - warp-cache:/home/dfsph/.cache/warp
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

volumes:
  dfsph-data:
  warp-cache:
