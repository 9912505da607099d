"""A CPU-sized analogue of the paper's 288 k dam break, for stability experiments of the warm starts.

The paper's column is 6 m high at d = 0.0794 m and Δt = 3 ms: H/d ≈ 75 and √(gH)·Δt/d ≈ 0.29. This one keeps both
numbers with a 3 × 3 m column only 4 layers deep (d = 0.04 m, Δt = 2.14 ms, 22 500 particles) in an 8 × 4 m box, and
runs 1.3 s (past the impact on the far wall, where `filtered` fails on the GPU). `--half`: a 1.5 m column in a 4 × 2 m
box at Δt = 3 ms for 1.0 s. One JSON line per configuration: outcome, largest speed, steps above 20 m/s, mean density
iterations. `--trace-from K`: from step K on, one line a step about the fastest particles (neighbour counts, density,
stored κ), the instrumented run that located `filtered`'s explosion (archive/results/warmstart.md).

    python benchmarks/dam_analogue.py '{"warm_start": "splishsplash"}' '{"warm_start": "filtered", "warm_start_clamp": 1}'
    python benchmarks/dam_analogue.py --trace-from 470 '{"warm_start": "filtered", "warm_start_min_density": 0.8}'
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation, SimulationFailed  # noqa: E402

FULL = ({"kind": "dam_break", "box": [8.0, 4.0, 0.16], "fluid": [3.0, 3.0, 0.16], "spacing": 0.04}, 0.00214, 1.3)
HALF = ({"kind": "dam_break", "box": [4.0, 2.0, 0.16], "fluid": [1.5, 1.5, 0.16], "spacing": 0.04}, 0.003, 1.0)


def trace(sim: Simulation, r) -> str:
    """The five fastest particles: id, speed, fluid / boundary neighbours, density, stored density κ."""
    n = sim.capacity
    v = np.linalg.norm(sim.state.v.numpy()[:n, :3], axis=1)
    nf, nb, rho, ks, pid = (a.numpy()[:n] for a in (sim.solver.storage.nbr_count, sim.solver.storage.bnbr_count, sim.state.rho, sim.state.ks, sim.state.pid))
    top = np.argsort(v)[-5:][::-1]
    x = sim.state.x.numpy()[top[0], :3]
    return (f"step {r.step}: iterations {r.density_iterations}/{r.divergence_iterations}; fastest at x = {[round(float(c), 3) for c in x]}; "
            + ", ".join(f"id {pid[t]} {v[t]:.1f} m/s nf {nf[t]} nb {nb[t]} ρ {rho[t]:.0f} κ-store {ks[t]:.2e}" for t in top))


def run(params: dict, half: bool = False, trace_from: int = 0, device: str = "cpu", dt_scale: float = 1.0) -> dict:
    scene, dt, t_end = HALF if half else FULL
    sim = Simulation(JobSpec(scene=scene, params=params | {"dt": dt * dt_scale}), device=device)
    t0, speeds, its, status, lost = time.time(), [], [], "finished", 0
    try:
        while sim.time < t_end:
            r = sim.step()
            speeds.append(r.max_speed)
            its.append(r.density_iterations)
            lost = r.lost
            if trace_from and r.step >= trace_from:
                print(trace(sim, r), flush=True)
    except SimulationFailed as e:
        status = f"failed: {e}"
    v = np.array(speeds)
    return {"params": params, "half": half, "dt": dt * dt_scale, "status": status, "steps": len(its), "max_speed": float(v.max()),
            "step_of_max": int(v.argmax()) + 1, "steps_above_20": int((v > 20).sum()), "density_iterations": float(np.mean(its)),
            "lost": lost, "wall_s": time.time() - t0}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("params", nargs="+", help="SolverParams as JSON, one run each")
    ap.add_argument("--half", action="store_true", help="the half-size column at Δt = 3 ms")
    ap.add_argument("--dt-scale", type=float, default=1.0, help="Δt as a multiple of the analogue's (a stability margin: how much harder it can be pushed)")
    ap.add_argument("--trace-from", type=int, default=0, help="print the fastest particles every step from this step on")
    a = ap.parse_args()
    for arg in a.params:
        print(json.dumps(run(json.loads(arg), a.half, a.trace_from, dt_scale=a.dt_scale)), flush=True)
