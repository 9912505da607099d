"""Check the GPU against the CPU on the same small scene before trusting a timing."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation  # noqa: E402

spec = JobSpec(scene={"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05},
               numerics={"precision": "fp64"}, params={"warm_start": "off"})
out = {}
for dev in ("cpu", "cuda:0"):
    sim = Simulation(spec, device=dev)
    recs = [sim.step() for _ in range(20)]
    out[dev] = (sim.snapshot(), recs)
dx = np.abs(out["cpu"][0]["x"] - out["cuda:0"][0]["x"]).max()
it = [(a.density_iterations, b.density_iterations) for a, b in zip(out["cpu"][1], out["cuda:0"][1])]
print(f"gpu_check: max |x_cpu - x_gpu| after 20 fp64 steps = {dx:.3e} m; density iterations cpu/gpu {it[-5:]}")
