"""What this server agrees to run: caps on steps, simulated time and estimated run time (docs/server.md).

A job is refused before it is queued when its worst case exceeds a cap: the step count of a fixed Δt,
or under adaptive Δt the simulated time over the smallest Δt it may take. The run-time estimate is
coarse on purpose (a few constants per device kind, measured on the H100 and on a loaded 2-core CPU):
it tells a week-long job from a minute-long one, not 10 minutes from 12.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the CLI reads the defaults without loading Warp
    from solver import JobSpec

DEFAULT_MAX_STEPS = 10_000_000
DEFAULT_MAX_SIM_TIME = 3600.0  # simulated seconds
DEFAULT_MAX_RUN_HOURS = 24.0
# no cap may go above this: step counts are stored as SQLite's 64-bit integers, and 10^12 steps is centuries anyway
CEILING_STEPS = 10**12

ENV = {"max_steps": "DFSPH_MAX_STEPS", "max_sim_time": "DFSPH_MAX_SIM_TIME", "max_run_hours": "DFSPH_MAX_RUN_HOURS"}


@dataclass(frozen=True)
class StepCost:
    """Wall time of one step: a fixed part plus, per fluid particle, a part for the neighbour search, forces and
    integration and a part per solver iteration (archive/results/step_time.md: 1.1 M particles, 12 + 2 iterations
    6.5 ms and 51 iterations 19.7 ms on the H100; the CPU figures from 125 and 1728 particles at 3 and 23 iterations)."""

    overhead_ms: float
    ns_per_particle: float
    ns_per_particle_iteration: float


STEP_COST = {"cuda": StepCost(0.1, 1.1, 0.32), "cpu": StepCost(1.0, 2500.0, 470.0)}
# iterations a step takes when the thresholds, not the minimum or maximum, decide (the 288 k and 1.1 M dam breaks: 29-50)
TYPICAL_DENSITY_ITERATIONS = 30
TYPICAL_DIVERGENCE_ITERATIONS = 2


@dataclass(frozen=True)
class Limits:
    max_steps: int = DEFAULT_MAX_STEPS
    max_sim_time: float = DEFAULT_MAX_SIM_TIME
    max_run_hours: float = DEFAULT_MAX_RUN_HOURS

    def __post_init__(self):
        if not (isinstance(self.max_steps, int) and 1 <= self.max_steps <= CEILING_STEPS):
            raise ValueError(f"max_steps must be an integer from 1 to {CEILING_STEPS:,}, got {self.max_steps!r}")
        for name in ("max_sim_time", "max_run_hours"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")

    @classmethod
    def from_env(cls, environ=None, **given) -> Limits:
        """Caps from keyword arguments where given (not None), else from DFSPH_MAX_* in the environment, else the defaults."""
        environ = os.environ if environ is None else environ
        kw = {}
        for name, var in ENV.items():
            value = given.get(name)
            if value is None and environ.get(var):
                text = environ[var]
                try:
                    value = int(text) if name == "max_steps" else float(text)
                except ValueError:
                    raise ValueError(f"{var}={text!r} is not a number") from None
            if value is not None:
                kw[name] = value
        return cls(**kw)

    def exceeded(self, spec: JobSpec, fluid: int, device: str) -> str | None:
        """Why this server refuses `spec` (with `fluid` particles on `device`), or None when it fits every cap."""
        if spec.steps is None and spec.time > self.max_sim_time:
            return (f"time {spec.time:.6g} s of simulated time is more than this server's limit of {self.max_sim_time:g} s "
                    f"(--max-sim-time)")
        steps = worst_case_steps(spec)
        if steps > self.max_steps:
            how = ("time / min(dt, dt_min) under adaptive dt" if spec.steps is None and spec.params.adaptive_dt
                   else "time / dt" if spec.steps is None else "steps")
            return (f"job has up to {_count(steps)} steps ({how}), more than this server's limit of {self.max_steps:,} "
                    f"(--max-steps)")
        ms = step_ms(spec, fluid, device)
        hours = steps * ms / 3.6e6
        if hours > self.max_run_hours:
            return (f"job would run about {hours:,.1f} h ({_count(steps)} steps of about {ms:.3g} ms with {fluid:,} fluid "
                    f"particles on {device}), more than this server's limit of {self.max_run_hours:g} h (--max-run-hours)")
        return None


def worst_case_steps(spec: JobSpec) -> float:
    """The most steps the job can take, as a float (a huge time over a tiny Δt is inf, not an OverflowError)."""
    if spec.steps is not None:
        return float(spec.steps)
    p = spec.params
    dt = min(p.dt, p.dt_min) if p.adaptive_dt else p.dt  # adaptive Δt stays in [min(dt, dt_min), dt]
    try:
        return max(1.0, spec.time / dt)
    except OverflowError:
        return math.inf


def step_ms(spec: JobSpec, fluid: int, device: str) -> float:
    cost = STEP_COST["cuda" if device.startswith("cuda") else "cpu"]
    p = spec.params
    iterations = min(max(TYPICAL_DENSITY_ITERATIONS, p.min_density_iterations), p.max_density_iterations)
    if p.divergence_solver:
        iterations += min(max(TYPICAL_DIVERGENCE_ITERATIONS, p.min_divergence_iterations), p.max_divergence_iterations)
    per_particle = cost.ns_per_particle + iterations * cost.ns_per_particle_iteration
    if spec.backend.precision == "fp64":
        per_particle *= 2  # twice the bytes to move in every pass
    return cost.overhead_ms + fluid * per_particle * 1e-6


def _count(steps: float) -> str:
    return f"{steps:,.0f}" if steps < 1e15 else f"{steps:.3g}"
