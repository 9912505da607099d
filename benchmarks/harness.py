"""How every case is timed: warm-up, synchronise, device events, medians over repeats, the machine named.

One place for the rules, so that a figure from one suite compares with a figure from another:

- warm-up steps first (Warp compiles a kernel on its first launch, a CUDA graph is captured on the first
  step of its settings), then the device is synchronised;
- each repeat is one batch of steps between two `wp.Event(enable_timing=True)` on CUDA (the host clock
  on the CPU); the step's own figure is the median of the solver's per-step device time (`ms_total`);
- the value of a metric is the median over repeats, its noise half the spread of the repeats;
- every row names the card, its driver, the Warp version and the commit.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import statistics
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import warp as wp

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Machine:
    card: str
    driver: str
    device: str
    warp: str

    @staticmethod
    def of(device: str) -> Machine:
        """The card and driver (nvidia-smi) for a CUDA device, the processor for the CPU."""
        if device.startswith("cuda"):
            d = wp.get_device(device)
            name, driver = d.name, _nvidia_smi("driver_version", d.ordinal) or "unknown"
        else:
            name, driver = _cpu_name(), "none"
        return Machine(card=name, driver=driver, device=device, warp=wp.config.version)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "cpu"


def _nvidia_smi(field: str, index: int) -> str | None:
    try:
        out = subprocess.run(["nvidia-smi", f"--query-gpu={field}", "--format=csv,noheader", "-i", str(index)],
                             capture_output=True, text=True, timeout=10).stdout.strip()
        return out.splitlines()[0] if out else None
    except (OSError, IndexError, subprocess.SubprocessError):
        return None


def commit() -> str:
    """The commit the code ran at (short hash, '+dirty' when the tree differs); DFSPH_COMMIT overrides (a copy without .git)."""
    if os.environ.get("DFSPH_COMMIT"):
        return os.environ["DFSPH_COMMIT"]
    try:
        h = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True,
                               timeout=10).stdout.strip()
        return (h + ("+dirty" if dirty else "")) if h else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def resolve_device(device: str | None) -> str:
    if device in (None, "", "auto"):
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    return "cuda:0" if device == "cuda" else device


class DeviceTimer:
    """Elapsed time of what runs inside the block: CUDA events on a GPU (synchronised at the end), the host clock on the CPU."""

    def __init__(self, device: str):
        self.cuda = device.startswith("cuda")
        self.device = device
        self.ms = 0.0

    def __enter__(self):
        if self.cuda:
            wp.synchronize_device(self.device)
            self._e0, self._e1 = wp.Event(self.device, enable_timing=True), wp.Event(self.device, enable_timing=True)
            wp.record_event(self._e0)
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        if self.cuda:
            wp.record_event(self._e1)
            wp.synchronize_event(self._e1)
            self.ms = wp.get_event_elapsed_time(self._e0, self._e1)
        else:
            self.ms = 1000.0 * (time.perf_counter() - self._t0)
        return False


@dataclass
class Measured:
    """A metric's value: the median over repeats, and half their spread (0 for one repeat)."""

    value: float
    noise: float = 0.0
    repeats: int = 1

    @staticmethod
    def of(samples: list[float]) -> Measured:
        samples = [float(s) for s in samples]
        if not samples:
            return Measured(float("nan"), 0.0, 0)
        return Measured(statistics.median(samples), (max(samples) - min(samples)) / 2, len(samples))


@dataclass
class StepTiming:
    ms_per_step: Measured  # median of the solver's per-step device time, median over repeats
    batch_ms_per_step: Measured  # events around each repeat's batch of steps ÷ steps (host gaps included)
    records: list  # the timed steps' records, every repeat


def time_steps(sim, device: str, steps: int, warmup: int, repeats: int, pipelined: bool = True) -> StepTiming:
    """Warm up, then `repeats` batches of `steps` steps of `sim` on `device` (through `advance`, or `step` one by one)."""
    run = sim.advance if pipelined else (lambda n: [sim.step() for _ in range(n)])
    if warmup:
        run(warmup)
    per_step, per_batch, records = [], [], []
    for _ in range(max(1, repeats)):
        with DeviceTimer(device) as t:
            recs = run(steps)
        per_step.append(statistics.median(r.ms_total for r in recs))
        per_batch.append(t.ms / max(1, len(recs)))
        records += recs
    return StepTiming(Measured.of(per_step), Measured.of(per_batch), records)


def device_pool_bytes(device: str) -> int:
    """Bytes in use in the device's memory pool (0 on the CPU): what building a simulation grows it by is its memory."""
    return int(wp.get_mempool_used_mem_current(device)) if device.startswith("cuda") else 0
