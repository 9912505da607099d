"""GPU benchmark: a whole simulation, wall clock from set-up to the last step (the paper's Table 1 unit).

Default: the paper's 288 k dam break, 5 s of simulated time at Δt = 3 ms (1667 steps), the paper's
thresholds, for each warm-start mode given. Reports wall time (set-up included and excluded), mean
iterations, lost particles, largest speed, the fluid's mechanical energy over time (`--energy-every`,
sampling excluded from the wall time), and how the run ended (finished / failed at step k).

    python benchmarks/whole_run.py [--preset dam_break_288k] [--time 5] [--modes splishsplash,filtered]
                                   [--params '{"adaptive_dt": true}'] [--json out.json]

The fastest whole run found (H100: 3.02–3.14 s wall with compiled kernels, every run finished; results/dam_h100/):

    python benchmarks/whole_run.py --modes filtered --params '{"warm_start_clamp": 1.0}' --numerics '{"max_ejected": 10}' --batch 50
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from common import PINNED  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402
from solver.config import PRESETS  # noqa: E402
from solver.errors import SimulationFailed  # noqa: E402


def run(preset: str, sim_time: float, params: dict, numerics: dict, device: str, energy_every: int = 0, batch: int = 1) -> dict:
    t0 = time.perf_counter()
    sim = Simulation(JobSpec(scene=PRESETS[preset], params=params, numerics=numerics), device=device)
    t1 = time.perf_counter()
    recs, status, energy = [], "finished", []
    def sample():
        # mechanical energy per unit mass [J/kg]: ½|v|² − g·x, mean over the fluid (host copy; not timed)
        e = sim.energy()
        energy.append({"t": sim.time, "e": e["total"], "fluid": e["fluid"]})

    sample()
    t_sample = 0.0
    try:
        while sim.time < sim_time - 1e-9:
            if batch > 1 and not sim.params.adaptive_dt:
                left = max(1, round((sim_time - sim.time) / sim.params.dt))
                recs += sim.advance(min(batch, left))  # stats read while the next step runs
            else:
                recs.append(sim.step())
            if energy_every and len(recs) % energy_every == 0:
                ts = time.perf_counter()
                sample()
                t_sample += time.perf_counter() - ts
    except SimulationFailed as e:
        status = f"failed at step {e.step}: {e.reason}"
    t2 = time.perf_counter() - t_sample
    return {
        "preset": preset, "params": params, "batch": batch, "numerics": numerics, "status": status, "steps": len(recs), "simulated_s": sim.time,
        "fluid": sim.initial_fluid, "wall_s_total": t2 - t0, "wall_s_steps": t2 - t1, "setup_s": t1 - t0,
        "ms_step_median": statistics.median(r.ms_total for r in recs) if recs else None,
        "density_iterations_mean": statistics.mean(r.density_iterations for r in recs) if recs else None,
        "divergence_iterations_mean": statistics.mean(r.divergence_iterations for r in recs) if recs else None,
        "density_error_mean": statistics.mean(r.density_error for r in recs) if recs else None,
        "lost_last": recs[-1].lost if recs else None, "ejected_last": recs[-1].ejected if recs else None, "max_speed": max(r.max_speed for r in recs) if recs else None,
        "front_x_last": recs[-1].front_x if recs else None,
        "dt_mean": statistics.mean(r.dt for r in recs) if recs else None,
        "energy_j_per_kg": energy,  # must not grow: gravity and pressure only move potential into kinetic energy, viscosity removes it
        "energy_max_over_initial": max(e["e"] for e in energy) / energy[0]["e"] if energy else None,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="dam_break_288k")
    ap.add_argument("--time", type=float, default=5.0)
    ap.add_argument("--modes", default="splishsplash,filtered")
    ap.add_argument("--params", default="{}", help="extra SolverParams as JSON")
    ap.add_argument("--pinned", action="store_true", help="12 density + 2 divergence iterations every step (the paper's normalisation)")
    ap.add_argument("--numerics", default="{}", help="Numerics as JSON")
    ap.add_argument("--energy-every", type=int, default=0, help="sample the mechanical energy every k steps (0: start only)")
    ap.add_argument("--batch", type=int, default=1, help="> 1: Simulation.advance(batch), the host reading each step's stats during the next")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    out = []
    for mode in a.modes.split(","):
        params = (PINNED if a.pinned else {}) | json.loads(a.params) | {"warm_start": mode}
        r = run(a.preset, a.time, params, json.loads(a.numerics), a.device, a.energy_every, a.batch)
        out.append(r)
        print(json.dumps({k: v for k, v in r.items() if k != "energy_j_per_kg"}), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
