"""Mean vertical force on immersed spheres of several radii (in spacings) against the buoyancy ρ0gV.

The sphere's particles sit at R − (½ − shell_offset)·d (docs/solver.md, "The sphere's surface"); shell_offset was
fitted on R = 4, 6 and 10 d, so the radii here are the ones it was not fitted on. Each tank leaves `--margin`
spacings of fluid around the sphere; free settling (`--settle` s), then the mean over `--measure` s.

    python benchmarks/sphere_radii.py --device cuda:0 --radii 3 5 7 8 12 15        # GPU
    python benchmarks/sphere_radii.py --device cpu --radii 3 5 --spacing 0.1        # CPU, small

Prints `R_over_d mean_Fy/ρ0gV std_Fy/ρ0gV fluid` per radius.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver import JobSpec, Simulation  # noqa: E402


def sphere_scene(radius_d: float, spacing: float, margin: float, settle: float) -> dict:
    R = radius_d * spacing
    side = 2 * R + 2 * margin * spacing
    return {"kind": "immersed_sphere", "box": [side, side + 2 * spacing, side], "fluid_height": side, "radius": R,
            "spacing": spacing, "settle_time": settle}


def measure(radius_d: float, spacing: float, margin: float, settle: float, measure_s: float, device: str, params: dict) -> dict:
    sim = Simulation(JobSpec(scene=sphere_scene(radius_d, spacing, margin, settle), params=params), device=device)
    recs = []
    while sim.time < settle + measure_s - 1e-9:
        recs.append(sim.step())
    s = sim.summary(recs)["solids"][0]
    return {"R_over_d": radius_d, "mean": s["force_y_over_buoyancy"], "std": s["force_y_std_over_buoyancy"], "fluid": sim.capacity}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--radii", type=float, nargs="+", default=[3, 5, 7, 8, 12, 15])
    ap.add_argument("--spacing", type=float, default=0.05)
    ap.add_argument("--margin", type=float, default=5.0, help="spacings of fluid between the sphere and the walls")
    ap.add_argument("--settle", type=float, default=1.2)
    ap.add_argument("--measure", type=float, default=0.4)
    ap.add_argument("--dt", type=float, default=0.004)
    ap.add_argument("--warm-start", default="splishsplash")
    ap.add_argument("--device", default="cuda:0")
    a = ap.parse_args()
    for r in a.radii:
        row = measure(r, a.spacing, a.margin, a.settle, a.measure, a.device, {"dt": a.dt, "warm_start": a.warm_start})
        print(f"{row['R_over_d']:g} {row['mean']:.4f} {row['std']:.4f} {row['fluid']}", flush=True)


if __name__ == "__main__":
    main()
