"""What several benchmarks share: the paper's normalisation, the card's name, a settled step time."""

from __future__ import annotations

import platform
import statistics
import subprocess

# The paper's normalisation: every step exactly 12 density and 2 divergence iterations (min = max).
PINNED = {"min_density_iterations": 12, "max_density_iterations": 12, "min_divergence_iterations": 2, "max_divergence_iterations": 2}


def card(device: str = "cuda:0") -> str:
    """The GPU's name (nvidia-smi), or the processor's for a CPU run."""
    if not device.startswith("cuda"):
        return platform.processor() or "cpu"
    try:
        return subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True, text=True,
                              timeout=10).stdout.strip().splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return device


def median_step_ms(sim, steps: int, warmup: int = 8) -> float:
    """Median device time of `steps` steps after `warmup` (compilation and graph capture out of it)."""
    for _ in range(warmup):
        sim.step()
    return statistics.median(sim.step().ms_total for _ in range(steps))
