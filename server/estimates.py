"""What a job will cost before it is queued: fluid particles, device memory, steps and a run time.

The run time is steps × ms per step. The ms per step is scaled linearly in the fluid particle count
from the finished job on this device whose count is nearest (within a factor 10), or, with none,
from a per-device constant (docs/estimates.md says where the constants come from)."""

from __future__ import annotations

import math

from solver import JobSpec, estimate_memory

from .jobs import Invalid, JobManager, TooLarge

# ns per fluid particle per step, and the floor of a step (launches, host work), with no measurement yet
DEFAULT_NS_PER_PARTICLE_STEP = {"cpu": 20000.0, "cuda": 5.4}
MIN_MS_PER_STEP = {"cpu": 2.0, "cuda": 0.5}
RECENT_JOBS = 50  # finished jobs looked at for a measurement
MAX_SCALE = 10.0  # a measurement is used for counts up to this factor away from its own


def _family(device: str) -> str:
    return "cuda" if device.startswith("cuda") else "cpu"


def measured_jobs(manager: JobManager) -> list[tuple[int, int, float]]:
    """(job id, fluid particles, median ms per step) of recent finished jobs on this server's device."""
    store = manager.store
    done = store.count_jobs("done")
    out = []
    for job in store.list_jobs("done", RECENT_JOBS, max(0, done - RECENT_JOBS), meshes=False):
        s = job["summary"] or {}
        fluid = (s.get("particles") or {}).get("fluid")
        ms = s.get("ms_per_step_median")
        if s.get("device") == manager.device and fluid and ms and ms > 0:
            out.append((job["id"], int(fluid), float(ms)))
    return out


def ms_per_step(manager: JobManager, fluid: int) -> tuple[float, str]:
    """Estimated ms per step for `fluid` particles here, and where the number comes from."""
    family = _family(manager.device)
    floor = MIN_MS_PER_STEP[family]
    near = [(abs(math.log(f / fluid)), j, f, ms) for j, f, ms in measured_jobs(manager) if 1 / MAX_SCALE <= f / fluid <= MAX_SCALE]
    if near:
        _, job_id, f, ms = min(near)
        return max(floor, ms * fluid / f), f"scaled from job {job_id} ({f:,} particles at {ms:.3g} ms a step)"
    ns = DEFAULT_NS_PER_PARTICLE_STEP[family]
    return max(floor, fluid * ns * 1e-6), f"this lab's default for {family} ({ns:g} ns per particle-step; nothing measured nearby yet)"


def estimate(manager: JobManager, spec: JobSpec) -> dict:
    """Particles, bytes, steps and seconds of `spec` on this server; `refused` says why it would not be queued."""
    try:
        mem = estimate_memory(spec, manager.device)
    except (ArithmeticError, ValueError, MemoryError) as e:  # as check_spec: a 422, like POST /jobs
        raise Invalid(f"scene cannot be sized: {e}") from None
    refused = None
    try:
        manager.check_spec(spec)
    except TooLarge as e:  # too big for this server: still sized, so the form can say by how much
        refused = e.message
    steps = spec.n_steps()
    exact = steps is not None
    if steps is None:  # adaptive Δt: as many steps as at the largest Δt (a lower bound)
        steps = max(1, math.ceil(spec.time / spec.params.dt))
    ms, basis = ms_per_step(manager, max(1, mem["fluid"]))
    return {"device": manager.device, "fluid": mem["fluid"], "boundary": mem["boundary"], "bytes": mem["bytes"],
            "host_bytes": mem["host_bytes"],
            "steps": steps, "steps_exact": exact, "ms_per_step": ms, "seconds": steps * ms / 1000.0, "basis": basis,
            "refused": refused}


def estimate_experiment(manager: JobManager, configs: list[tuple[dict, JobSpec]], repeats: int) -> dict:
    """The sum over an experiment's jobs (each configuration `repeats` times), in the order they would run."""
    per = [estimate(manager, spec) for _, spec in configs]
    refused = next((f"configuration {c}: {e['refused']}" for (c, _), e in zip(configs, per) if e["refused"]), None)
    return {"device": manager.device, "jobs": len(per) * repeats, "fluid": max(e["fluid"] for e in per),
            "bytes": max(e["bytes"] for e in per), "host_bytes": max(e["host_bytes"] for e in per), "steps": repeats * sum(e["steps"] for e in per),
            "steps_exact": all(e["steps_exact"] for e in per), "seconds": repeats * sum(e["seconds"] for e in per),
            "basis": per[0]["basis"], "refused": refused}
