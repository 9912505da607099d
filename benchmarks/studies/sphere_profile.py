"""What a prepared sphere state is: the fluid's motion and its layers on the sphere at the end of the preparation.

Prepares the CPU middle sphere (R = 0.6 m = 6 d, box 2.4 m filled to 2.1 m, d = 0.1 m) with no warm start, `settle` s of
settling (velocity damped by `damping` a step) then `free` s of free steps, and prints one JSON line: mean F_y / ρ0gV and
its std over the last 50 steps, the mean and largest speed in the tank, the number density of fluid particles in shells
of 0.25 d around the sphere (in units of the lattice's), their mean density, and how many trapped particles were taken out.

    python benchmarks/sphere_profile.py <damping> <settle s> <free s>      # e.g. 0 1.5 0, or 0.02 1.5 1.5
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation  # noqa: E402


def main():
    damp, settle, free = (float(v) for v in sys.argv[1:4])
    scene = {"kind": "immersed_sphere", "spacing": 0.1, "box": [2.4, 2.4, 2.4], "fluid_height": 2.1, "radius": 0.6,
             "settle_time": settle, "settle_damping": damp}
    sim = Simulation(JobSpec(scene=scene, params={"warm_start": "off"}), device="cpu")
    fy = []
    while sim.time < settle + free - 1e-9:
        r = sim.step()
        fy.append(r.forces["sphere"][1] / sim.solids[1].buoyancy)
    s = sim.snapshot()
    sphere = sim.solids[1]
    c, R, d = np.asarray(sphere.center), sphere.radius, scene["spacing"]
    dist = (np.linalg.norm(s["x"] - c, axis=1) - R) / d
    edges = np.arange(-0.5, 3.01, 0.25)
    count, _ = np.histogram(dist, edges)
    shell = 4 * np.pi * ((R + edges[1:] * d) ** 3 - (R + edges[:-1] * d) ** 3) / 3
    rho = [float(s["rho"][(dist >= a) & (dist < b)].mean()) if ((dist >= a) & (dist < b)).any() else None
           for a, b in zip(edges[:-1], edges[1:])]
    speed = np.linalg.norm(s["v"], axis=1)
    print(json.dumps({"damping": damp, "settle": settle, "free": free, "fy_last50_mean": float(np.mean(fy[-50:])),
                      "fy_last50_std": float(np.std(fy[-50:])), "mean_speed": float(speed.mean()), "max_speed": float(speed.max()),
                      "shell_edges_d": edges.tolist(), "number_density_over_lattice": [round(float(x), 3) for x in count * d**3 / shell],
                      "rho_mean": [None if x is None else round(x, 1) for x in rho]}))


if __name__ == "__main__":
    main()
