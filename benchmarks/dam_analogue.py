"""A CPU-sized analogue of the paper's 288 k dam break, for stability experiments of the warm starts.

The paper's column is 6 m high at d = 0.0794 m and Δt = 3 ms: H/d ≈ 75 and √(gH)·Δt/d ≈ 0.29. This one keeps both
numbers with a 3 × 3 m column only 4 layers deep (d = 0.04 m, Δt = 2.14 ms, 22 500 particles) in an 8 × 4 m box, and
runs 1.3 s (past the impact on the far wall, where `filtered` fails on the GPU). One JSON line per configuration:
outcome, largest speed, steps above 20 m/s, mean density iterations.

    python benchmarks/dam_analogue.py '{"warm_start": "splishsplash"}' '{"warm_start": "filtered", "warm_start_clamp": 1}'
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver import JobSpec, Simulation, SimulationFailed  # noqa: E402

SCENE = {"kind": "dam_break", "box": [8.0, 4.0, 0.16], "fluid": [3.0, 3.0, 0.16], "spacing": 0.04}
DT, T_END = 0.00214, 1.3


def run(params: dict, device: str = "cpu") -> dict:
    sim = Simulation(JobSpec(scene=SCENE, params=params | {"dt": DT}), device=device)
    t0, speeds, its, status, lost = time.time(), [], [], "finished", 0
    try:
        while sim.time < T_END:
            r = sim.step()
            speeds.append(r.max_speed)
            its.append(r.density_iterations)
            lost = r.lost
    except SimulationFailed as e:
        status = f"failed: {e}"
    v = np.array(speeds)
    return {"params": params, "status": status, "steps": len(its), "max_speed": float(v.max()), "step_of_max": int(v.argmax()) + 1,
            "steps_above_20": int((v > 20).sum()), "density_iterations": float(np.mean(its)), "lost": lost, "wall_s": time.time() - t0}


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(json.dumps(run(json.loads(arg))), flush=True)
