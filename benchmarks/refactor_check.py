"""GPU check: the solver's speed and memory through public calls only, runnable against any commit.

Prints `name value unit` lines: the pinned 1.1 M dam-break step (12 + 2 iterations, the paper's normalisation),
the 288 k dam break's whole run (`--time` s, the failure rule relaxed to max_ejected = 10 so every warm start
finishes), the paper's sphere step (after a short settling phase) and device memory per fluid particle. The spec
is written in the former `numerics` layout, which both the old and the new `JobSpec` accept, so the same command
compares two checkouts side by side (copy this file into the other checkout's benchmarks/ first):

    for tree in /path/to/main /path/to/branch; do (cd $tree && python -m benchmarks.refactor_check --label $(basename $tree)); done

`--coarse 4 --device cpu --time 0.05` is a CPU smoke test of the script (every spacing × 4).

Repeat it (A B A B): the card's clock drifts by about 1 % between runs.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

import warp as wp

from solver import JobSpec, Simulation
from solver.errors import SimulationFailed

PINNED = {"warm_start": "splishsplash", "min_density_iterations": 12, "max_density_iterations": 12, "min_divergence_iterations": 2, "max_divergence_iterations": 2}


def used_bytes(device: str) -> int:
    """Device memory in use (CUDA; 0 on the CPU, where the memory line is meaningless)."""
    if not device.startswith("cuda"):
        return 0
    wp.synchronize_device(device)
    if wp.is_mempool_enabled(device):
        return int(wp.get_mempool_used_mem_current(device))
    d = wp.get_device(device)
    return int(d.total_memory - d.free_memory)


def pinned_step(device: str, steps: int, coarse: float) -> tuple[float, float]:
    gc.collect()
    before = used_bytes(device)
    sim = Simulation(JobSpec.model_validate({"scene": {"kind": "dam_break", "spacing": 0.05 * coarse}, "params": PINNED}), device=device)
    per_particle = (used_bytes(device) - before) / sim.capacity
    for _ in range(10):
        sim.step()
    ms = statistics.median(sim.step().ms_total for _ in range(steps))
    return ms, per_particle


def as_before(params: dict) -> dict:
    """`params` with the fields a newer checkout derives for `filtered` set to what an older one runs (the store
    applied everywhere), where the checkout has them."""
    from solver.config import SolverParams

    if params.get("warm_start") != "filtered":
        return params
    older = {"warm_start_where": "everywhere", "warm_start_min_density": 0.0}
    return params | {k: v for k, v in older.items() if k in SolverParams.model_fields}


WHOLE_RUN = {"filtered": {"warm_start": "filtered", "warm_start_clamp": 1.0}, "splishsplash": {"warm_start": "splishsplash"}}


def whole_run(device: str, sim_time: float, warm_start: str, coarse: float) -> dict:
    """The run's wall time with set-up, split into the set-up, the steps' wall time and their GPU time (the sum of
    the steps' own timings), so that a difference between two checkouts can be placed."""
    gc.collect()
    spec = {"scene": {"kind": "dam_break", "spacing": 0.0794 * coarse}, "params": as_before(WHOLE_RUN[warm_start]), "numerics": {"max_ejected": 10},
            "time": sim_time}
    t0 = time.perf_counter()
    sim = Simulation(JobSpec.model_validate(spec), device=device)
    wp.synchronize_device(device)
    t_setup = time.perf_counter()
    status, recs = "finished", []
    try:
        while sim.time < sim_time - 1e-9:
            left = max(1, round((sim_time - sim.time) / sim.params.dt))
            recs += sim.advance(min(50, left))
    except SimulationFailed as e:
        status = f"failed_at_{e.step}"
    wp.synchronize_device(device)
    t_end = time.perf_counter()
    return {"wall": t_end - t0, "status": status, "setup": t_setup - t0, "steps_wall": t_end - t_setup, "steps": len(recs),
            "steps_gpu": sum(r.ms_total for r in recs) / 1000, "its": statistics.mean(r.density_iterations for r in recs) if recs else 0.0}


# every setting the newer scene-derived defaults would fill in, set, so that both checkouts run the same solve
SPHERE_PARAMS = {"min_density_iterations": 2, "filter_blend": 0.1, "warm_start_clamp": 1.0}


def sphere_step(device: str, steps: int, warm_start: str, coarse: float) -> tuple[float, float]:
    gc.collect()
    # the shell where the older checkout puts it (its default), so both step over the same boundary particles
    spec = {"scene": {"kind": "immersed_sphere", "settle_time": 0.03, "spacing": 0.05 * coarse, "shell_offset": 0.06},
            "params": as_before(SPHERE_PARAMS | {"warm_start": warm_start})}
    sim = Simulation(JobSpec.model_validate(spec), device=device)
    while sim.time < 0.03 + 1e-9:
        sim.step()
    for _ in range(5):
        sim.step()
    recs = [sim.step() for _ in range(steps)]
    return statistics.median(r.ms_total for r in recs), statistics.mean(r.density_iterations for r in recs)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--time", type=float, default=5.0, help="simulated seconds of the 288 k whole run")
    ap.add_argument("--label", default="", help="prefix of every printed name (e.g. main / branch)")
    ap.add_argument("--coarse", type=float, default=1.0, help="every spacing × this (a quick CPU check: 4)")
    a = ap.parse_args()
    wp.init()  # the memory probe may be the first call into warp
    pre = f"{a.label}." if a.label else ""
    ms, bpp = pinned_step(a.device, a.steps, a.coarse)
    print(f"{pre}pinned_1.1M_step {ms:.4f} ms", flush=True)
    print(f"{pre}device_memory_per_particle {bpp:.1f} B", flush=True)
    for ws in ("filtered", "splishsplash"):
        w = whole_run(a.device, a.time, ws, a.coarse)
        print(f"{pre}whole_288k_{ws}_{a.time:g}s {w['wall']:.3f} s_wall ({w['status']})", flush=True)
        print(f"{pre}whole_288k_{ws}_setup {w['setup']:.3f} s", flush=True)
        print(f"{pre}whole_288k_{ws}_steps_wall {w['steps_wall']:.3f} s ({w['steps']} steps)", flush=True)
        print(f"{pre}whole_288k_{ws}_steps_gpu {w['steps_gpu']:.3f} s", flush=True)
        print(f"{pre}whole_288k_{ws}_density_iterations {w['its']:.3f}", flush=True)
    for ws in ("filtered", "splishsplash"):
        ms, its = sphere_step(a.device, a.steps, ws, a.coarse)
        print(f"{pre}sphere_step_{ws} {ms:.4f} ms", flush=True)
        print(f"{pre}sphere_density_iterations_{ws} {its:.2f}", flush=True)  # a step's time follows its iterations


if __name__ == "__main__":
    main()
