# The DFSPH lab on a GPU host (needs Docker with the NVIDIA container toolkit):
#   export DFSPH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
#   docker compose -f docker/compose.yaml up -d --build
# API and dashboard: http://127.0.0.1:8000 (docs at /docs); 3D viewer: http://127.0.0.1:8080.
# Ports are published on the host's loopback only; reach them from another machine through an SSH
# tunnel (ssh -L 8000:127.0.0.1:8000 -L 8080:127.0.0.1:8080 gpu-host), or set DFSPH_BIND=0.0.0.0
# to publish on every interface (the token then guards every mutating route).
# Without a visible GPU the entrypoint logs "no GPU visible: running on the CPU (slow)" and runs on the CPU.
#
# Profile "ray" (docs/ray.md): the lab as the Ray head and GPU workers that run its jobs:
#   export DFSPH_RAY_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
#   DFSPH_RAY_HEAD=1 docker compose -f docker/compose.yaml --profile ray up -d --build
# Each ray-worker container offers every GPU of its host; workers on other hosts join with
# `ray start --address=HEAD:6379` (docs/ray.md). Ray's ports are not published on the host.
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
      DFSPH_RAY_HEAD: ${DFSPH_RAY_HEAD:-0}  # 1: start a Ray head here and run the jobs on its workers
      DFSPH_RAY_GPUS_PER_JOB: ${DFSPH_RAY_GPUS_PER_JOB:-1}
      DFSPH_RAY_SMALL_JOB_GPUS: ${DFSPH_RAY_SMALL_JOB_GPUS:-}
      RAY_AUTH_MODE: token
      RAY_AUTH_TOKEN: ${DFSPH_RAY_TOKEN:-}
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

  ray-worker:
    profiles: [ray]
    image: dfsph-lab:latest
    depends_on: [lab]
    restart: unless-stopped
    # not the lab's entrypoint: a Ray node that joins the head and runs jobs on this host's GPUs
    entrypoint: ["ray", "start", "--address=lab:6379", "--block", "--disable-usage-stats"]
    environment:
      RAY_AUTH_MODE: token
      RAY_AUTH_TOKEN: ${DFSPH_RAY_TOKEN:?set DFSPH_RAY_TOKEN to a secret token shared by the head and its workers}
    volumes:
      - warp-cache:/home/dfsph/.cache/warp
    shm_size: 2gb  # Ray's object store lives in /dev/shm
    deploy:
      replicas: 1  # one Ray node per host: it offers all of the host's GPUs
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: all
              capabilities: [gpu]

volumes:
  dfsph-data:
  warp-cache:
