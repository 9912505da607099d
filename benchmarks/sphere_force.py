"""Immersed sphere at rest (the paper's Tables 5–7 set-up): force on the sphere against ρ0·g·V.

    python benchmarks/sphere_force.py [--device cuda:0] [--spacing 0.05] [--time 1.0]
Prints one JSON line per configuration (warm start off / splishsplash at the paper's thresholds).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver import JobSpec, Simulation  # noqa: E402


def run(spacing: float, measure_time: float, settle: float, params: dict, device: str) -> dict:
    scene = {"kind": "immersed_sphere", "spacing": spacing, "settle_time": settle}
    sim = Simulation(JobSpec(scene=scene, params=params), device=device)
    recs, t0 = [], time.perf_counter()
    while sim.time < settle + measure_time - 1e-9:
        recs.append(sim.step())
    s = sim.summary(recs)
    sph = s["solids"][0]
    return {"params": params, "fluid": sim.capacity, "steps": len(recs), "wall_s": time.perf_counter() - t0,
            "ms_per_step": s["ms_per_step_median"], "iterations": s["iterations"],
            "fy_over_buoyancy": sph["force_y_over_buoyancy"], "fy_std_over_buoyancy": sph["force_y_std_over_buoyancy"],
            "buoyancy": sph["buoyancy"], "fy_mean": sph["force_mean"][1], "fy_std": sph["force_std"][1]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--spacing", type=float, default=0.05)
    ap.add_argument("--time", type=float, default=1.0)
    ap.add_argument("--settle", type=float, default=1.0)
    a = ap.parse_args()
    for params in ({"warm_start": "off"}, {"warm_start": "splishsplash"}):
        print(json.dumps(run(a.spacing, a.time, a.settle, params, a.device)), flush=True)


if __name__ == "__main__":
    main()
