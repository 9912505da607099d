#!/bin/sh
# Container entrypoint: choose the Warp device, then exec the command (by default `dfsph serve ...`).
# - DFSPH_DEVICE set (cpu, cuda, cuda:N): used as is.
# - otherwise: cuda when Warp sees a CUDA device, else cpu with the log line
#   "no GPU visible: running on the CPU (slow)".
# `--device X` is appended to `dfsph serve` unless the command already has --device.
# DFSPH_DRY_RUN=1 prints the final command instead of exec'ing it (used by tests/test_docker.py).
set -eu

log() { echo "dfsph-entrypoint: $*" >&2; }

cuda_devices() {
    # Prints the number of CUDA devices Warp can use; 0 when warp or the driver is missing.
    python -c "import warp; warp.config.quiet = True; print(warp.get_cuda_device_count())" 2>/dev/null | tail -n 1 || true
}

if [ "$#" -eq 0 ]; then
    set -- dfsph serve --host 0.0.0.0 --port 8000 --data /data --viewer-host 0.0.0.0
fi

ray_head=0
if [ "$1" = "dfsph" ] && [ "${2:-}" = "serve" ] && [ "${DFSPH_RAY_HEAD:-0}" = "1" ]; then
    # The lab as the Ray head (compose profile "ray", docs/ray.md): it schedules and writes, the
    # workers' GPUs run the jobs, so the head offers no GPU of its own and the workers pick their device.
    ray_head=1
    if [ "${RAY_AUTH_MODE:-}" = "token" ] && [ -z "${RAY_AUTH_TOKEN:-}" ]; then
        log "DFSPH_RAY_HEAD=1 needs the cluster's token: set DFSPH_RAY_TOKEN (compose passes it as RAY_AUTH_TOKEN)"
        exit 2
    fi
    case " $* " in
        *" --ray"*) ;;
        *) set -- "$@" --ray auto ;;
    esac
    if [ -z "${DFSPH_DEVICE:-}" ]; then
        DFSPH_DEVICE=auto
    fi
fi

if [ "$1" = "dfsph" ] && [ "${2:-}" = "serve" ] && [ "${DFSPH_DEVICE:-}" = "auto" ]; then
    log "DFSPH_DEVICE=auto: each Ray worker runs on the best device it has"
elif [ "$1" = "dfsph" ] && [ "${2:-}" = "serve" ]; then
    has_device=0
    for arg in "$@"; do
        case "$arg" in
            --device|--device=*) has_device=1 ;;
        esac
    done
    if [ "$has_device" -eq 0 ]; then
        device="${DFSPH_DEVICE:-}"
        if [ -z "$device" ]; then
            n="$(cuda_devices)"
            case "$n" in
                ''|*[!0-9]*) n=0 ;;
            esac
            if [ "$n" -gt 0 ]; then
                device=cuda
                log "$n CUDA device(s) visible: running on the GPU (--device cuda)"
            else
                device=cpu
                log "no GPU visible: running on the CPU (slow)"
            fi
        else
            log "DFSPH_DEVICE=$device"
        fi
        set -- "$@" --device "$device"
    fi
    case " $* " in
        *" --host 127.0.0.1 "*|*" --host localhost "*) ;;
        *) if [ -z "${DFSPH_TOKEN:-}" ] && [ -z "${DFSPH_TOKEN_FILE:-}" ]; then
               log "DFSPH_TOKEN and DFSPH_TOKEN_FILE are empty: the server refuses a non-loopback bind without a token"
           fi ;;
    esac
fi

# Ray's ports (GCS 6379, the dashboard) stay on the compose network; the dashboard binds loopback.
RAY_HEAD_CMD="ray start --head --port=${DFSPH_RAY_PORT:-6379} --num-gpus=0 --dashboard-host=127.0.0.1 --disable-usage-stats"
if [ "${DFSPH_DRY_RUN:-0}" = "1" ]; then
    if [ "$ray_head" -eq 1 ]; then
        echo "$RAY_HEAD_CMD && $*"
    else
        echo "$*"
    fi
    exit 0
fi
if [ "$ray_head" -eq 1 ]; then
    $RAY_HEAD_CMD >&2
fi
exec "$@"
